"""Funnel algorithm with clearance: the shortest path of a disk of radius r through a channel.

The channel is a sequence of portals (the crossed edges, each with a left and a right vertex as
seen in the direction of travel).  Every portal vertex carries a circle of radius ``r``; the path
passes left vertices on their right (turning counter-clockwise around them) and right vertices on
their left (clockwise).  The string-pulling funnel (Lee & Preparata; the "simple stupid funnel"
formulation) runs on the *tangent directions* from the apex circle to the portal circles
instead of the directions to the portal points.  The result is a sequence of wrapped circles;
consecutive ones are joined by their common tangent, and each circle contributes an arc of
radius ``r`` between its incoming and outgoing tangent points, so the path is G1 (tangent
continuous) by construction.

A *node* is ``(x, y, k, key)``: centre (ENU m), signed radius ``k`` (+r for a left vertex,
-r for a right vertex, 0 for the start or goal point) and a hashable identity.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["FunnelError", "funnel_nodes", "tangent_direction"]

Node = tuple[float, float, float, object]


class FunnelError(ValueError):
    """The channel admits no tangent path (internal; the search rejects the channel)."""


def tangent_direction(a: Node, b: Node) -> tuple[float, float]:
    """Unit direction of the common tangent leaving node ``a`` towards node ``b``.

    With ``left(d) = (-d_y, d_x)``, the tangent point on node ``i`` is ``c_i - k_i left(d)``;
    ``d`` solves ``D = t d + k left(d)`` with ``D = c_b - c_a``, ``k = k_b - k_a``,
    ``t = sqrt(|D|^2 - k^2)``.  Returns (0, 0) when ``a`` and ``b`` are the same node.

    Raises
    ------
    FunnelError
        If the circles are too close for this tangent (``|D| < |k|``).
    """
    if a[3] == b[3] and a[2] == b[2]:
        return (0.0, 0.0)
    dx = b[0] - a[0]
    dy = b[1] - a[1]
    k = b[2] - a[2]
    D2 = dx * dx + dy * dy
    t2 = D2 - k * k
    if t2 <= 0.0 or D2 == 0.0:
        if D2 > 0.0 and t2 > -1e-12 * D2:
            t2 = 0.0
        else:
            raise FunnelError(f"no tangent between nodes {a[3]!r} and {b[3]!r}")
    t = math.sqrt(t2)
    # d = (t D - k left(D)) / |D|^2, left(D) = (-dy, dx)
    ux = (t * dx + k * dy) / D2
    uy = (t * dy - k * dx) / D2
    return (ux, uy)


def _same(a: Node, b: Node) -> bool:
    return a[3] == b[3] and a[2] == b[2]


def _cross(u: tuple[float, float], v: tuple[float, float]) -> float:
    return u[0] * v[1] - u[1] * v[0]


def funnel_nodes(portals: Sequence[tuple[Node, Node]]) -> list[Node]:
    """Nodes wrapped by the shortest disk path through ``portals``.

    Parameters
    ----------
    portals : sequence of (left, right) nodes
        The first is ``(start, start)``, the last ``(goal, goal)``; in between the crossed
        edges in order, as seen by a traveller going from start to goal.

    Returns
    -------
    list of nodes
        ``[start, wrapped nodes..., goal]``.
    """
    n = len(portals)
    apex = portals[0][0]
    left = right = apex
    apex_i = left_i = right_i = 0
    # tangent directions from the apex to the current left and right nodes, kept up to date
    d_left = d_right = (0.0, 0.0)
    out = [apex]
    goal = portals[-1][0]
    i = 1
    guard = 0
    shot_from = -1
    while i < n:
        guard += 1
        if guard > 8 * n * n + 64:
            raise FunnelError("funnel did not terminate")
        if i == n - 1 and apex_i != shot_from:
            # the goal may be in plain sight although inside a circle's angular shadow (it can
            # lie short of a circle the tangent test would wrap): check the straight shot
            shot_from = apex_i
            if _direct_shot(apex, goal, portals, apex_i):
                out.append(goal)
                return out
        L, R = portals[i]
        # right side: tighten if the new right is counter-clockwise of the current right
        dR = tangent_direction(apex, R)
        if d_right[0] * dR[1] - d_right[1] * dR[0] >= 0.0:
            same_apex_right = apex[3] == right[3] and apex[2] == right[2]
            if same_apex_right or d_left[0] * dR[1] - d_left[1] * dR[0] < 0.0:
                right, right_i, d_right = R, i, dR
            else:
                # the right crosses over the left: the left node becomes the apex
                if not _same(out[-1], left):
                    out.append(left)
                apex, apex_i = left, left_i
                left = right = apex
                left_i = right_i = apex_i
                d_left = d_right = (0.0, 0.0)
                i = apex_i + 1
                continue
        # left side: tighten if the new left is clockwise of the current left
        dL = tangent_direction(apex, L)
        if d_left[0] * dL[1] - d_left[1] * dL[0] <= 0.0:
            same_apex_left = apex[3] == left[3] and apex[2] == left[2]
            if same_apex_left or d_right[0] * dL[1] - d_right[1] * dL[0] > 0.0:
                left, left_i, d_left = L, i, dL
            else:
                if not _same(out[-1], right):
                    out.append(right)
                apex, apex_i = right, right_i
                left = right = apex
                left_i = right_i = apex_i
                d_left = d_right = (0.0, 0.0)
                i = apex_i + 1
                continue
        i += 1
    if out[-1][3] != goal[3]:
        out.append(goal)
    return out


def _direct_shot(apex: Node, goal: Node, portals: Sequence[tuple[Node, Node]], apex_i: int) -> bool:
    """True if the tangent from ``apex`` to ``goal`` passes every later portal between its
    circles: left nodes on its left and right nodes on its right, each at least its radius away.
    """
    d = tangent_direction(apex, goal)
    if d == (0.0, 0.0):
        return False
    # tangent point on the apex: c - k left(d), left(d) = (-dy, dx)
    px = apex[0] + apex[2] * d[1]
    py = apex[1] - apex[2] * d[0]
    gx, gy = goal[0], goal[1]
    sx, sy = gx - px, gy - py
    L2 = sx * sx + sy * sy
    if L2 == 0.0:
        return False
    for k in range(apex_i + 1, len(portals) - 1):
        for node, side in ((portals[k][0], 1.0), (portals[k][1], -1.0)):
            if node[3] == apex[3]:
                continue
            cx, cy, rad = node[0], node[1], abs(node[2])
            wx, wy = cx - px, cy - py
            if side * (sx * wy - sy * wx) <= 0.0:
                return False
            t = max(0.0, min(1.0, (wx * sx + wy * sy) / L2))
            if math.hypot(wx - t * sx, wy - t * sy) < rad * (1.0 - 1e-12) - 1e-12:
                return False
    return True


def _turn(din: tuple[float, float], dout: tuple[float, float]) -> float:
    return math.atan2(din[0] * dout[1] - din[1] * dout[0], din[0] * dout[0] + din[1] * dout[1])


def repair_nodes(nodes: list[Node], portals: Sequence[tuple[Node, Node]]) -> list[Node]:
    """Make a wrapped-node sequence consistent: every node turned the right way, every portal
    vertex kept at its radius from the tangents.

    The string-pulling test compares tangent directions, which is exact for points but can be
    fooled by circles (a target can lie short of a circle inside its angular shadow).  This pass
    removes a node the path turns the wrong way around, inserts the portal vertex that a tangent
    passes too close to (on its own side, in channel order), and repeats until neither happens.

    Raises
    ------
    FunnelError
        If no consistent sequence is found.
    """
    first: dict[object, int] = {}
    last: dict[object, int] = {}
    verts: list[Node] = []
    for k, (L, R) in enumerate(portals[1:-1], start=1):
        for node in (L, R):
            key = (node[3], node[2])
            if key not in first:
                first[key] = k
                verts.append(node)
            last[key] = k
    pos = {(n[3], n[2]): (0 if n[3] == "start" else len(portals) - 1 if n[3] == "goal"
                          else first[(n[3], n[2])]) for n in nodes}
    seq = list(nodes)
    for _ in range(4 * len(portals) + 8):
        dirs = [tangent_direction(seq[i], seq[i + 1]) for i in range(len(seq) - 1)]
        # 1. a node turned the wrong way: drop the worst
        worst, worst_i = 1e-9, -1
        for i in range(1, len(seq) - 1):
            tr = _turn(dirs[i - 1], dirs[i]) * (1.0 if seq[i][2] > 0 else -1.0)
            if -tr > worst:
                worst, worst_i = -tr, i
        if worst_i > 0:
            del seq[worst_i]
            continue
        # 2. a portal vertex closer than its radius to a tangent: insert the worst
        worst, ins = 1e-9, None
        for i in range(len(seq) - 1):
            a, b = seq[i], seq[i + 1]
            d = dirs[i]
            px, py = a[0] + a[2] * d[1], a[1] - a[2] * d[0]
            qx, qy = b[0] + b[2] * d[1], b[1] - b[2] * d[0]
            sx, sy = qx - px, qy - py
            L2 = sx * sx + sy * sy
            lo = pos[(a[3], a[2])]
            hi = pos[(b[3], b[2])]
            for v in verts:
                key = (v[3], v[2])
                if last[key] < lo - 1 or first[key] > hi + 1:
                    continue
                if key in pos or (v[3], -v[2]) in pos and v[3] in (a[3], b[3]):
                    continue
                wx, wy = v[0] - px, v[1] - py
                t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, (wx * sx + wy * sy) / L2))
                gap = abs(v[2]) - math.hypot(wx - t * sx, wy - t * sy)
                if gap > worst * max(1.0, abs(v[2])):
                    worst, ins = gap / max(1.0, abs(v[2])), (i + 1, first[key], v)
        if ins is None:
            return seq
        i, k, v = ins
        seq.insert(i, v)
        pos[(v[3], v[2])] = k
    raise FunnelError("funnel repair did not converge")
