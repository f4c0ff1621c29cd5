"""Channel search: A* over triangle traversals of a :class:`NavMesh` with the clearance test.

A search state is a triangle together with the edge through which it was entered.  Moving from
triangle ``t`` across its edge ``j`` is allowed when the edge is unconstrained and the disk of
radius ``r`` can traverse ``t`` from the entry edge to edge ``j`` (``width >= 2 r`` at the
corner the two edges share; from the start triangle, ``|edge j| >= 2 r``).

Costs.  Every mesh vertex is an obstacle point, so the disk centre crosses an edge in the
sub-segment that stays ``r`` from both endpoints (the *shrunk* edge).

* ``first`` (the paper's Triplanner behaviour): ``g`` follows a point that is pulled along the
  shrunk edges towards the goal (the crossing of the segment to the goal, else the better end),
  which approximates the length of the final path; ``h`` is the Euclidean distance to the goal.
  The first channel reaching the goal triangle whose funnel path passes verification is taken.
* ``lower bounds`` (used by the best mode): ``g`` is a lower bound on the length of any path
  through the channel prefix (the larger of the parent's bound plus the distance between
  consecutive shrunk edges, and the distance from the start to the shrunk edge), ``h`` the
  distance from the shrunk edge to the goal; ``f = g + h`` is admissible, so a branch and
  bound over channels can stop once ``f`` reaches the best length found.
"""

from __future__ import annotations

import heapq
import math
from array import array
from collections.abc import Callable, Iterator

import numpy as np

from gcs_planner.checkpoints import checkpoint

__all__ = ["Channel", "MeshTables", "iter_channels_first", "iter_channels_bounded"]

_LOOP_CHECK_DEPTH = 24

#: (triangles in order, crossed edges as (triangle, local edge) in order)
Channel = tuple[list[int], list[tuple[int, int]]]


def _flat(arr, code: str) -> array:
    out = array(code)
    flat = np.ascontiguousarray(arr, dtype=np.float64 if code == "d" else np.int64).reshape(-1)
    out.frombytes(memoryview(flat).cast("B"))  # one copy, straight from the buffer
    return out


class MeshTables:
    """Flat copies of the mesh arrays (``array.array``) for the search's inner loop.

    Edge id ``3 t + j`` is edge ``j`` of triangle ``t`` (vertices ``j`` and ``j + 1``).
    """

    def __init__(self, mesh) -> None:
        tri = mesh.triangles
        nb = mesh.neighbors
        T = tri.shape[0]
        # local index of the shared edge in the neighbour
        back = np.full((T, 3), -1, dtype=np.int64)
        rows, cols = np.nonzero(nb >= 0)
        back[rows, cols] = np.argmax(nb[nb[rows, cols]] == rows[:, None], axis=1)
        X = mesh.vertices_m[:, 0][tri]
        Y = mesh.vertices_m[:, 1][tri]
        AX, AY = X.reshape(-1), Y.reshape(-1)
        DX = np.roll(X, -1, axis=1).reshape(-1) - AX
        DY = np.roll(Y, -1, axis=1).reshape(-1) - AY
        L = np.hypot(DX, DY)
        Ls = np.where(L > 0, L, 1.0)
        self.tri = _flat(tri, "q")
        self.x = _flat(mesh.vertices_m[:, 0], "d")
        self.y = _flat(mesh.vertices_m[:, 1], "d")
        self.ax = _flat(AX, "d")
        self.ay = _flat(AY, "d")
        self.ux = _flat(DX / Ls, "d")
        self.uy = _flat(DY / Ls, "d")
        self.elen = _flat(L, "d")
        self.enb = _flat(nb, "q")
        self.eback = _flat(back, "q")
        self.width = _flat(mesh.width_m, "d")


def traversal_width(tb: MeshTables, t: int, e_in: int, j: int) -> float:
    """Width (m) of the traversal of ``t`` from edge ``e_in`` (-1: start) to edge ``j``."""
    if e_in < 0:
        return tb.elen[3 * t + j]
    return tb.width[3 * t + ((e_in + 1) % 3 if j == (e_in + 1) % 3 else e_in)]


def _shrunk_edge(tb: MeshTables, t: int, j: int, r: float) -> tuple[float, float, float, float]:
    eid = 3 * t + j
    L = tb.elen[eid]
    ux, uy = tb.ux[eid], tb.uy[eid]
    ax = tb.ax[eid] + r * ux
    ay = tb.ay[eid] + r * uy
    return (ax, ay, ax + (L - 2 * r) * ux, ay + (L - 2 * r) * uy)


def _pt_seg(px, py, ax, ay, bx, by) -> float:
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / L2))
    return math.hypot(px - ax - t * dx, py - ay - t * dy)


def _seg_seg(e, f) -> float:
    ax, ay, bx, by = e
    cx, cy, dx, dy = f
    # proper intersection -> 0
    d1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    d3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    if d1 * d2 < 0.0 and d3 * d4 < 0.0:
        return 0.0
    return min(
        _pt_seg(ax, ay, cx, cy, dx, dy),
        _pt_seg(bx, by, cx, cy, dx, dy),
        _pt_seg(cx, cy, ax, ay, bx, by),
        _pt_seg(dx, dy, ax, ay, bx, by),
    )


def _corner_ok(tb: MeshTables, t: int, e_in: int, j: int, two_r: float) -> bool:
    return traversal_width(tb, t, e_in, j) >= two_r


def _reconstruct(nodes_t, nodes_e, nodes_parent, nodes_exit, k) -> Channel:
    tris = []
    crossed = []
    while k >= 0:
        tris.append(nodes_t[k])
        p = nodes_parent[k]
        if p >= 0:
            crossed.append((nodes_t[p], nodes_exit[k]))
        k = p
    tris.reverse()
    crossed.reverse()
    return tris, crossed


class _FirstOf:
    """``seq[k][0]`` as ``view[k]`` (the triangle of a node tuple)."""

    __slots__ = ("seq",)

    def __init__(self, seq) -> None:
        self.seq = seq

    def __getitem__(self, k: int) -> int:
        return self.seq[k][0]


def iter_channels_first(
    tb: MeshTables, ts: int, tg: int, start, goal, r: float, *, max_expansions: int = 2_000_000
) -> Iterator[Channel]:
    """Channels in the order A* with the pulled-point cost reaches the goal triangle."""
    sx, sy = start
    gx, gy = goal
    two_r = 2.0 * r
    if ts == tg:
        yield [ts], []
    AX, AY, UX, UY, ELEN, ENB, EBACK, W = (
        tb.ax, tb.ay, tb.ux, tb.uy, tb.elen, tb.enb, tb.eback, tb.width)
    hypot = math.hypot
    push = heapq.heappush
    pop = heapq.heappop
    inf = math.inf
    # node k: (triangle, entry edge, g, x, y); parent and exit edge kept apart for the path
    nodes = [(ts, -1, 0.0, sx, sy)]
    nodes_parent = [-1]
    nodes_exit = [-1]
    best_g: dict[int, float] = {ts * 4 + 3: 0.0}
    get_best = best_g.get
    heap = [(hypot(gx - sx, gy - sy), 0)]
    expansions = 0
    while heap:
        f, k = pop(heap)
        t, e_in, g, px, py = nodes[k]
        if g > get_best(t * 4 + (3 if e_in < 0 else e_in), inf):
            continue
        if t == tg and k > 0:
            yield _reconstruct(_FirstOf(nodes), None, nodes_parent, nodes_exit, k)
            continue
        expansions += 1
        if expansions > max_expansions:
            return
        if not expansions & 4095:
            checkpoint("channel search")
        base = 3 * t
        e_next = (e_in + 1) % 3
        rx = gx - px
        ry = gy - py
        for j in (0, 1, 2):
            if j == e_in:
                continue
            eid = base + j
            n = ENB[eid]
            if n < 0:
                continue
            L = ELEN[eid]
            if e_in < 0:
                if L < two_r:
                    continue
            elif W[base + (e_next if j == e_next else e_in)] < two_r:
                continue
            ux = UX[eid]
            uy = UY[eid]
            ax = AX[eid] + r * ux
            ay = AY[eid] + r * uy
            sxe = (L - two_r) * ux
            sye = (L - two_r) * uy
            # pull point: crossing of p->goal with the shrunk edge, else its better end
            den = rx * sye - ry * sxe
            if den != 0.0:
                wx = ax - px
                wy = ay - py
                tt = (wx * sye - wy * sxe) / den
                uu = (wx * ry - wy * rx) / den
                if 0.0 <= tt <= 1.0 and 0.0 <= uu <= 1.0:
                    qx = ax + uu * sxe
                    qy = ay + uu * sye
                else:
                    den = 0.0
            if den == 0.0:
                bx = ax + sxe
                by = ay + sye
                da = hypot(ax - px, ay - py) + hypot(gx - ax, gy - ay)
                db = hypot(bx - px, by - py) + hypot(gx - bx, gy - by)
                if da <= db:
                    qx, qy = ax, ay
                else:
                    qx, qy = bx, by
            g2 = g + hypot(qx - px, qy - py)
            back = EBACK[eid]
            key = n * 4 + back
            if g2 >= get_best(key, inf):
                continue
            best_g[key] = g2
            nodes.append((n, back, g2, qx, qy))
            nodes_parent.append(k)
            nodes_exit.append(j)
            push(heap, (g2 + hypot(gx - qx, gy - qy), len(nodes) - 1))


def iter_channels_bounded(
    tb: MeshTables,
    ts: int,
    tg: int,
    start,
    goal,
    r: float,
    *,
    upper_bound: Callable[[], float],
    per_state: int = 4,
    max_expansions: int = 400_000,
) -> Iterator[tuple[float, Channel]]:
    """Branch and bound over channels in order of an admissible lower bound ``f``.

    Yields ``(f, channel)`` for channels reaching the goal triangle while ``f`` is below
    ``upper_bound()`` (re-read after each yield, so the caller can tighten it).  Each state
    (triangle, entry edge) is expanded at most ``per_state`` times, which keeps the search
    finite; short loops (a triangle twice within 24 steps) are not expanded.
    """
    sx, sy = start
    gx, gy = goal
    two_r = 2.0 * r
    d0 = math.hypot(gx - sx, gy - sy)
    if ts == tg:
        yield d0, ([ts], [])
    nodes_t = [ts]
    nodes_e = [-1]
    nodes_parent = [-1]
    nodes_exit = [-1]
    nodes_edge = [(sx, sy, sx, sy)]
    nodes_g = [0.0]
    count: dict[tuple[int, int], int] = {}
    heap = [(d0, 0)]
    expansions = 0
    ub = upper_bound()
    while heap:
        f, k = heapq.heappop(heap)
        if f >= ub:
            return
        t = nodes_t[k]
        e_in = nodes_e[k]
        if t == tg and k > 0:
            yield f, _reconstruct(nodes_t, nodes_e, nodes_parent, nodes_exit, k)
            ub = upper_bound()
            continue
        key = (t, e_in)
        c = count.get(key, 0)
        if c >= per_state:
            continue
        count[key] = c + 1
        expansions += 1
        if expansions > max_expansions:
            return
        if not expansions & 4095:
            checkpoint("channel search")
        g = nodes_g[k]
        e_prev = nodes_edge[k]
        # triangles already on this channel (short walk up the parents)
        for j in range(3):
            if j == e_in:
                continue
            n = tb.enb[3 * t + j]
            if n < 0 or not _corner_ok(tb, t, e_in, j, two_r):
                continue
            # no short loops (around a vertex fan); longer ones are rejected by the caller
            p = k
            depth = 0
            loop = False
            while p >= 0 and depth < _LOOP_CHECK_DEPTH:
                if nodes_t[p] == n:
                    loop = True
                    break
                p = nodes_parent[p]
                depth += 1
            if loop:
                continue
            e = _shrunk_edge(tb, t, j, r)
            g2 = max(g + _seg_seg(e_prev, e), _pt_seg(sx, sy, *e))
            if n == tg:
                f2 = max(g2 + _pt_seg(gx, gy, *e), d0)
            else:
                f2 = g2 + _pt_seg(gx, gy, *e)
            if f2 >= ub:
                continue
            nodes_t.append(n)
            nodes_e.append(tb.eback[3 * t + j])
            nodes_parent.append(k)
            nodes_exit.append(j)
            nodes_edge.append(e)
            nodes_g.append(g2)
            heapq.heappush(heap, (f2, len(nodes_t) - 1))
