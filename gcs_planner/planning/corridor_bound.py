"""The shortest zero-clearance path inside a corridor: a lower bound for anything confined to it.

The optimal-control step keeps its trajectory inside the seed's corridor of triangles, so its
flight time is at least this length over the maximum speed (the *corridor bound*).  The path is
the classic funnel (string pulling) over the corridor's portals with radius 0: exact for a
sleeve of triangles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gcs_planner.errors import ConfigError
from gcs_planner.planning.funnel import funnel_nodes

__all__ = ["corridor_shortest_length_m", "corridor_shortest_path_m"]


def _portal(tri_a: np.ndarray, tri_b: np.ndarray, k: int):
    """(left, right) vertices of the edge shared by consecutive triangles, seen travelling
    from ``tri_a`` into ``tri_b``."""
    a, b = tri_a.tolist(), tri_b.tolist()  # Python floats: ~10x faster than numpy on 3 points
    tol = 1e-9 * (1.0 + max(abs(v) for row in a for v in row))
    shared = [i for i in range(3) if min(math.hypot(bx - a[i][0], by - a[i][1]) for bx, by in b) <= tol]
    if len(shared) != 2:
        raise ConfigError(f"corridor: triangles {k} and {k + 1} do not share an edge")
    p, q = tri_a[shared[0]], tri_a[shared[1]]
    c = tri_a[3 - shared[0] - shared[1]]
    cross = (q[0] - p[0]) * (c[1] - p[1]) - (q[1] - p[1]) * (c[0] - p[0])
    left, right = (q, p) if cross > 0 else (p, q)
    return left, right


def corridor_shortest_path_m(corridor: Sequence, start_xy_m, goal_xy_m) -> np.ndarray:
    """The vertices (N, 2) of the shortest path from start to goal inside the union of
    ``corridor``'s triangles (objects with ``vertices_m`` (3, 2), or (3, 2) arrays, in order,
    consecutive ones sharing an edge), ENU metres."""
    tris = [np.asarray(getattr(t, "vertices_m", t), float) for t in corridor]
    if not tris:
        raise ConfigError("corridor: needs at least one triangle")
    S = (float(start_xy_m[0]), float(start_xy_m[1]), 0.0, "start")
    G = (float(goal_xy_m[0]), float(goal_xy_m[1]), 0.0, "goal")
    portals = [(S, S)]
    for k in range(len(tris) - 1):
        left, right = _portal(tris[k], tris[k + 1], k)
        portals.append(((float(left[0]), float(left[1]), 0.0, ("v", *map(float, left))),
                        (float(right[0]), float(right[1]), 0.0, ("v", *map(float, right)))))
    portals.append((G, G))
    nodes = funnel_nodes(portals)
    return np.asarray([(n[0], n[1]) for n in nodes], float)


def corridor_shortest_length_m(corridor: Sequence, start_xy_m, goal_xy_m) -> float:
    """Length (m) of :func:`corridor_shortest_path_m`."""
    pts = corridor_shortest_path_m(corridor, start_xy_m, goal_xy_m)
    return float(sum(math.hypot(*(b - a)) for a, b in zip(pts[:-1], pts[1:], strict=True)))
