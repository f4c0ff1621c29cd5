"""The seed planner (the paper's Triplanner step): channel A* + funnel with arcs on a NavMesh.

``plan_seed`` checks the end points, searches channels (:mod:`.search`), turns each into a
Dubins-like path with the clearance funnel (:mod:`.funnel`), verifies the path's exact clearance
against the obstacle and area boundaries (:mod:`.verify`), and returns a :class:`SeedPath`.
A channel whose path fails verification is rejected and the search continues, so a returned
path never violates the clearance.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import shapely

from gcs_planner.checkpoints import checkpoint
from gcs_planner.errors import ConfigError, InputError, NoPathError
from gcs_planner.planning.funnel import (
    FunnelError,
    funnel_nodes,
    repair_nodes,
    tangent_direction,
)
from gcs_planner.planning.navmesh import NavMesh
from gcs_planner.planning.path import (
    ArcElement,
    CorridorTriangle,
    LineElement,
    SearchMode,
    SeedPath,
)
from gcs_planner.planning.search import (
    Channel,
    MeshTables,
    iter_channels_bounded,
    iter_channels_first,
)
from gcs_planner.planning.verify import SegmentTable, path_clearance_m

__all__ = ["plan_seed", "channel_path", "check_endpoint"]

log = logging.getLogger(__name__)

#: slack (m) allowed below the radius when verifying tangent contacts (rounding only)
VERIFY_SLACK_M = 1e-7
#: best mode stops once no channel can be shorter than best / (1 + BEST_TOLERANCE)
BEST_TOLERANCE = 0.002


def _tables(mesh: NavMesh) -> MeshTables:
    tb = mesh._cache.get("tables")
    if tb is None:
        tb = MeshTables(mesh)
        mesh._cache["tables"] = tb
    return tb


def _segment_table(mesh: NavMesh) -> SegmentTable:
    st = mesh._cache.get("seg_table")
    if st is None:
        S = mesh.segments_m
        st = mesh._cache["seg_table"] = SegmentTable(S[:, 0], S[:, 1], mesh.segment_grid)
    return st


def check_endpoint(name: str, xy: tuple[float, float], r: float, *, area, obstacles,
                   tree=None, in_free_space: bool | None = None,
                   distance_m: float | None = None) -> None:
    """The seed's rule for a start or goal: inside the area, in no obstacle, and at least the
    clearance radius ``r`` from every obstacle *and from the area's boundary* (a disk of radius
    r must fit there).  The one implementation: the seed search and the daemon's up-front
    checks both call it.

    ``area=None``: the area is not known to the caller (it depends on the request), so only
    the obstacles are checked.  ``tree`` (an STRtree of ``obstacles``), ``in_free_space``
    (known from a mesh lookup) and ``distance_m`` (the distance to the nearest obstacle or
    boundary, known from the mesh) only save work.

    Raises
    ------
    InputError
        Naming ``name`` and the position: outside the area (by how much), inside obstacle i
        (how deep), or closer than r (how close).
    """
    where = f"({xy[0]:.2f}, {xy[1]:.2f})"
    pt = shapely.Point(xy)
    if in_free_space is not True:
        if area is not None and not area.covers(pt):
            d = area.exterior.distance(pt)
            raise InputError(f"{name} {where} m is outside the area of interest by {d:.2f} m")
        tree = tree if tree is not None else shapely.STRtree(list(obstacles))
        for i in tree.query(pt, predicate="covered_by").tolist():
            depth = obstacles[i].exterior.distance(pt)
            raise InputError(f"{name} {where} m is inside obstacle {i} ({depth:.2f} m from its edge)")
        if in_free_space is False:
            raise InputError(f"{name} {where} m is not in the free space of the map")
    if distance_m is None:
        distance_m = float("inf") if area is None else float(area.boundary.distance(pt))
        if len(obstacles):
            tree = tree if tree is not None else shapely.STRtree(list(obstacles))
            i = tree.query_nearest(pt)
            if len(i):
                distance_m = min(distance_m, float(obstacles[int(i[0])].distance(pt)))
    if distance_m < r:
        raise InputError(
            f"{name} {where} m is {distance_m:.2f} m from the nearest obstacle or area boundary, "
            f"less than the clearance radius {r:.2f} m"
        )


def _check_endpoint(mesh: NavMesh, name: str, xy: tuple[float, float], r: float) -> int:
    """:func:`check_endpoint` with the mesh's point location and distances; the triangle."""
    t = mesh.locate(xy)
    if t < 0:
        tree = mesh._cache.get("obstacle_tree")
        if tree is None:
            tree = mesh._cache["obstacle_tree"] = shapely.STRtree(list(mesh.obstacles))
        check_endpoint(name, xy, r, area=mesh.area, obstacles=mesh.obstacles, tree=tree,
                       in_free_space=False)
    check_endpoint(name, xy, r, area=mesh.area, obstacles=mesh.obstacles, in_free_space=True,
                   distance_m=mesh.obstacle_distance_m(xy, search_m=r))
    return t


def channel_path(
    mesh: NavMesh, channel: Channel, start, goal, r: float, *, repair: bool = False
) -> tuple[tuple[LineElement | ArcElement, ...], float]:
    """Funnel a channel into tangent-continuous elements; returns (elements, length_m).

    With ``repair``, the funnel's wrapped nodes go through :func:`repair_nodes` first.

    Raises
    ------
    FunnelError
        If the channel admits no tangent path.
    """
    tb = _tables(mesh)
    tris, crossed = channel
    if start[0] == goal[0] and start[1] == goal[1]:
        return (LineElement(start, goal),), 0.0
    S = (start[0], start[1], 0.0, "start")
    G = (goal[0], goal[1], 0.0, "goal")
    portals = [(S, S)]
    for t, j in crossed:
        a, b = tb.tri[3 * t + j], tb.tri[3 * t + (j + 1) % 3]
        xa, ya = tb.x[a], tb.y[a]
        xb, yb = tb.x[b], tb.y[b]
        portals.append(((xb, yb, r, b), (xa, ya, -r, a)))
    portals.append((G, G))
    nodes = funnel_nodes(portals)
    if repair:
        nodes = repair_nodes(nodes, portals)
    elements: list[LineElement | ArcElement] = []
    dirs = [tangent_direction(nodes[i], nodes[i + 1]) for i in range(len(nodes) - 1)]
    length = 0.0
    prev_pt = (start[0], start[1])
    for i in range(len(nodes) - 1):
        d = dirs[i]
        if d == (0.0, 0.0):
            raise FunnelError("repeated node in funnel output")
        na, nb_ = nodes[i], nodes[i + 1]
        if i > 0:
            # arc around node i from the incoming to the outgoing tangent
            din = dirs[i - 1]
            cr = din[0] * d[1] - din[1] * d[0]
            dt = din[0] * d[0] + din[1] * d[1]
            turn = math.atan2(cr, dt)
            k = na[2]
            if (k > 0 and turn < -1e-9) or (k < 0 and turn > 1e-9):
                raise FunnelError(f"path turns the wrong way around vertex {na[3]!r}")
            if abs(turn) > 1e-12:
                sx, sy = prev_pt
                phi0 = math.atan2(sy - na[1], sx - na[0])
                sweep = max(turn, 0.0) if k > 0 else min(turn, 0.0)
                arc = ArcElement((na[0], na[1]), r, phi0, sweep, vertex_index=int(na[3]))
                elements.append(arc)
                length += arc.length_m
        # tangent points: p = c - k left(d), left(d) = (-dy, dx)
        p_out = (na[0] + na[2] * d[1], na[1] - na[2] * d[0]) if i > 0 else (start[0], start[1])
        if i + 1 < len(nodes) - 1:
            p_in = (nb_[0] + nb_[2] * d[1], nb_[1] - nb_[2] * d[0])
        else:
            p_in = (goal[0], goal[1])
        line = LineElement(p_out, p_in)
        if line.length_m > 1e-12:
            elements.append(line)
            length += line.length_m
        prev_pt = p_in
    if not elements:  # start and goal coincide (to rounding)
        elements.append(LineElement((start[0], start[1]), (goal[0], goal[1])))
        length = elements[0].length_m
    return tuple(elements), length


def _corridor(mesh: NavMesh, channel: Channel) -> tuple[CorridorTriangle, ...]:
    tb = _tables(mesh)
    P = mesh._cache.get("tri_vertices")
    if P is None:
        P = mesh._cache["tri_vertices"] = mesh.vertices_m[mesh.triangles]
        P.setflags(write=False)
    tris, crossed = channel
    out = []
    for i, t in enumerate(tris):
        entry = None
        exit_ = None
        if i > 0:
            pt, pj = crossed[i - 1]
            e = tb.eback[3 * pt + pj]
            entry = (e, (e + 1) % 3)
        if i < len(tris) - 1:
            j = crossed[i][1]
            exit_ = (j, (j + 1) % 3)
        out.append(CorridorTriangle(t, P[t], entry, exit_))
    return tuple(out)


def _evaluate(mesh, channel, start, goal, r):
    """(elements, length, clearance) of a channel's funnel path, or None if it is rejected.

    The plain funnel is tried first; if it fails (no tangent, a wrong turn, or a clearance
    violation) the wrapped nodes are repaired and the path is checked again.
    """
    table = _segment_table(mesh)
    for repair in (False, True):
        try:
            elements, length = channel_path(mesh, channel, start, goal, r, repair=repair)
        except FunnelError as exc:
            log.debug("channel path (repair=%s) failed: %s", repair, exc)
            continue
        clr = path_clearance_m(elements, table, r)
        if clr >= r - VERIFY_SLACK_M:
            return elements, length, clr
        log.debug("channel path (repair=%s): clearance %.6f m < %.6f m", repair, clr, r)
    log.debug("channel rejected")
    return None


def plan_seed(
    mesh: NavMesh,
    start_xy_m: Sequence[float],
    goal_xy_m: Sequence[float],
    radius_m: float,
    *,
    mode: SearchMode = SearchMode.FIRST,
) -> SeedPath:
    """Shortest disk path of radius ``radius_m`` from start to goal in a channel of ``mesh``.

    Parameters
    ----------
    mesh : NavMesh
        The refined triangulation (build once, query with any radius).
    start_xy_m, goal_xy_m : (x, y)
        End points, ENU m.
    radius_m : float
        Clearance and turn radius (m), > 0.
    mode : SearchMode
        FIRST (the first channel found, the paper's behaviour) or BEST (branch and bound over
        channels until no channel can beat the best by more than 0.2 %).

    Raises
    ------
    ConfigError
        Bad radius or mode.
    InputError
        Start or goal outside the area, inside an obstacle or closer than ``radius_m`` to one
        (the message gives the distance).
    NoPathError
        No channel lets a disk of this radius through (``radius_m`` is attached).
    """
    t0 = time.perf_counter()
    if not isinstance(mode, SearchMode):
        raise ConfigError(f"mode must be a SearchMode ({[m.name for m in SearchMode]}), got {mode!r}")
    r = float(radius_m)
    if not (r > 0 and math.isfinite(r)):
        raise ConfigError(f"radius_m must be a positive finite number, got {radius_m!r}")
    start = (float(start_xy_m[0]), float(start_xy_m[1]))
    goal = (float(goal_xy_m[0]), float(goal_xy_m[1]))
    for name, p in (("start", start), ("goal", goal)):
        if not all(math.isfinite(c) for c in p):
            raise InputError(f"{name} must be finite, got {p}")
    ts = _check_endpoint(mesh, "start", start, r)
    tg = _check_endpoint(mesh, "goal", goal, r)
    tb = _tables(mesh)

    best = None
    rejected = 0
    for channel in iter_channels_first(tb, ts, tg, start, goal, r):
        rejected += 1
        checkpoint("funnel")
        res = _evaluate(mesh, channel, start, goal, r)
        if res is not None:
            best = (res, channel)
            break
    if best is None and rejected:
        # every channel A* reached was rejected by the funnel or the verification (or none
        # exists): let the branch and bound revisit states through other channels before giving up
        for _f, channel in iter_channels_bounded(
            tb, ts, tg, start, goal, r, upper_bound=lambda: math.inf, per_state=2,
            max_expansions=200_000,
        ):
            if len(set(channel[0])) != len(channel[0]):
                continue
            checkpoint("funnel")
            res = _evaluate(mesh, channel, start, goal, r)
            if res is not None:
                best = (res, channel)
                break
    if best is None:
        raise NoPathError(
            f"no channel lets a disk of radius {r:.2f} m pass from ({start[0]:.2f}, "
            f"{start[1]:.2f}) to ({goal[0]:.2f}, {goal[1]:.2f})",
            radius_m=r,
        )
    if mode is SearchMode.BEST:
        holder = [best]

        def ub() -> float:
            return holder[0][0][1] / (1.0 + BEST_TOLERANCE)

        for _f, channel in iter_channels_bounded(tb, ts, tg, start, goal, r, upper_bound=ub):
            if len(set(channel[0])) != len(channel[0]):
                continue
            checkpoint("funnel")
            res = _evaluate(mesh, channel, start, goal, r)
            if res is not None and res[1] < holder[0][0][1]:
                holder[0] = (res, channel)
        best = holder[0]
    (elements, length, clr), channel = best
    return SeedPath(
        start_xy_m=start,
        goal_xy_m=goal,
        radius_m=r,
        elements=elements,
        length_m=length,
        corridor=_corridor(mesh, channel),
        query_time_s=time.perf_counter() - t0,
        mode=mode,
        min_clearance_m=clr,
    )
