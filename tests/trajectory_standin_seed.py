"""A stand-in seed (corridor + Dubins-like path), used only if ``gcs_planner.planning`` is absent.

Not the project's planner: a shapely CDT of the free space, A* over triangles with a crude width
test, the shortest path inside the channel polygon (visibility graph), its corners pushed out so
that fillets of radius r wrap the obstacle corners.  Duck-types planning's ``SeedPath``.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

from gcs_planner.trajectory.guess import samples_line_arc


@dataclass(frozen=True)
class _Tri:
    index: int
    vertices_m: np.ndarray


@dataclass(frozen=True)
class _Samples:
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1_m: np.ndarray


class StandinSeed:
    def __init__(self, corridor, points, radius_m, start, goal):
        self.corridor = corridor
        self.radius_m = radius_m
        self.start_xy_m = start
        self.goal_xy_m = goal
        self._points = points
        g = samples_line_arc(points, radius_m, 1.0)
        self.length_m = float(g.s_m[-1])

    def sample(self, spacing_m: float) -> _Samples:
        g = samples_line_arc(self._points, self.radius_m, spacing_m)
        return _Samples(g.s_m, g.x_m, g.y_m, g.heading_rad, g.curvature_1_m)


def _key(p):
    return (round(float(p[0]), 6), round(float(p[1]), 6))


def build_standin_seed(obstacles, area: Polygon, start, goal, radius_m: float) -> StandinSeed:
    free = shapely.segmentize(area.difference(shapely.union_all(list(obstacles))), 30.0)
    tris = [np.asarray(t.exterior.coords)[:3] for t in shapely.constrained_delaunay_triangles(free).geoms]
    edge_map: dict = {}
    for i, t in enumerate(tris):
        for j in range(3):
            e = tuple(sorted((_key(t[j]), _key(t[(j + 1) % 3]))))
            edge_map.setdefault(e, []).append(i)
    adj: dict = {i: [] for i in range(len(tris))}
    for e, ts in edge_map.items():
        if len(ts) == 2:
            a, b = np.asarray(e[0]), np.asarray(e[1])
            if np.hypot(*(a - b)) >= 2 * radius_m:
                adj[ts[0]].append((ts[1], e))
                adj[ts[1]].append((ts[0], e))
    polys = [Polygon(t) for t in tris]
    s_tri = next(i for i, p in enumerate(polys) if p.buffer(1e-9).contains(Point(start)))
    g_tri = next(i for i, p in enumerate(polys) if p.buffer(1e-9).contains(Point(goal)))
    # A* on (triangle, entry point = portal midpoint)
    dist = {s_tri: 0.0}
    prev: dict = {}
    pos = {s_tri: np.asarray(start, float)}
    heap = [(np.hypot(*(np.asarray(goal) - start)), s_tri)]
    seen = set()
    while heap:
        _, u = heapq.heappop(heap)
        if u in seen:
            continue
        seen.add(u)
        if u == g_tri:
            break
        for v, e in adj[u]:
            mid = (np.asarray(e[0]) + np.asarray(e[1])) / 2
            d = dist[u] + np.hypot(*(mid - pos[u]))
            if d < dist.get(v, math.inf):
                dist[v], prev[v], pos[v] = d, (u, e), mid
                heapq.heappush(heap, (d + np.hypot(*(np.asarray(goal) - mid)), v))
    chain = [g_tri]
    edges = []
    while chain[-1] != s_tri:
        u, e = prev[chain[-1]]
        edges.append(e)
        chain.append(u)
    chain.reverse()
    edges.reverse()
    # shortest path inside the channel polygon: visibility graph over its vertices
    channel = shapely.union_all([Polygon(tris[c]) for c in chain]).buffer(1e-6)
    verts = np.unique(np.round(np.concatenate([tris[c] for c in chain]), 6), axis=0)
    nodes = np.vstack([np.asarray(start, float), np.asarray(goal, float), verts])
    n = len(nodes)
    ii, jj = np.triu_indices(n, 1)
    segs = shapely.linestrings(np.stack([nodes[ii], nodes[jj]], axis=1))
    ok = shapely.covers(channel, segs)
    graph: dict = {k: [] for k in range(n)}
    for a_, b_ in zip(ii[ok], jj[ok], strict=True):
        d = float(np.hypot(*(nodes[a_] - nodes[b_])))
        graph[a_].append((b_, d))
        graph[b_].append((a_, d))
    best = {0: 0.0}
    back: dict = {}
    heap2 = [(0.0, 0)]
    done = set()
    while heap2:
        d, u = heapq.heappop(heap2)
        if u in done:
            continue
        done.add(u)
        if u == 1:
            break
        for v, w in graph[u]:
            if d + w < best.get(v, math.inf):
                best[v], back[v] = d + w, u
                heapq.heappush(heap2, (d + w, v))
    route = [1]
    while route[-1] != 0:
        route.append(back[route[-1]])
    route.reverse()
    corners = [(tuple(nodes[k]), 0) for k in route[1:-1]]
    # push corners out so fillets of radius r wrap them
    pts = [np.asarray(start, float)] + [np.asarray(c, float) for c, _ in corners] + [np.asarray(goal, float)]
    base = [p.copy() for p in pts]
    for _ in range(20):
        new = [pts[0]]
        for i in range(1, len(pts) - 1):
            d_in = pts[i] - pts[i - 1]
            d_out = pts[i + 1] - pts[i]
            d_in /= np.linalg.norm(d_in)
            d_out /= np.linalg.norm(d_out)
            phi = math.atan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], d_in @ d_out)
            bis = d_out - d_in
            nb = np.linalg.norm(bis)
            if nb < 1e-9:
                new.append(base[i])
                continue
            bis /= nb  # points to the inside of the turn
            new.append(base[i] - bis * radius_m / math.cos(abs(phi) / 2))
        new.append(pts[-1])
        pts = new
    tri_objs = tuple(_Tri(i, tris[c]) for i, c in enumerate(chain))
    return StandinSeed(tri_objs, [tuple(p) for p in pts], radius_m, tuple(start), tuple(goal))
