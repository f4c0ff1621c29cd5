"""``plan.png``: the map with obstacles, the search corridor, the seed and optimal paths, waypoints.

Also the paper-style figures of the demo: the seed over its corridor (Figs. 6, 9) and the
optimal path over its seed (Figs. 7, 10).  North up, equal aspect, metres with a feet axis.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon

from gcs_planner.figures.common import add_north_arrow, add_scale_bar, draw_obstacles  # noqa: E402


def _draw_corridor(ax, seed, *, label: str = "search corridor") -> None:
    for k, tri in enumerate(seed.corridor):
        v = np.asarray(tri.vertices_m, float)
        ax.add_patch(MplPolygon(v, closed=True, facecolor="#fde9a8", edgecolor="#9a7b1c",
                                linewidth=0.5, alpha=0.7, zorder=1,
                                label=label if k == 0 else None))


def _draw_seed(ax, seed, *, color="#d62728", style="-", label=None, circles=False) -> None:
    s = seed.sample(1.0)
    ax.plot(s.x_m, s.y_m, style, color=color, linewidth=1.8, zorder=5,
            label=label or f"seed path (R = {seed.radius_m:.1f} m, {seed.length_m:.0f} m)")
    if circles:
        first = True
        for el in seed.elements:
            center = getattr(el, "center_m", None)
            if center is not None:
                ax.add_patch(Circle(center, seed.radius_m, fill=False, edgecolor="#1f77b4",
                                    linewidth=0.8, zorder=4,
                                    label="clearance circles" if first else None))
                first = False


def _endpoints(ax, seed) -> None:
    ax.plot(*seed.start_xy_m, marker="*", color="#2ca02c", markersize=14, zorder=7,
            linestyle="none", label="start")
    ax.plot(*seed.goal_xy_m, marker="*", color="#d62728", markersize=14, zorder=7,
            linestyle="none", markeredgecolor="k", label="goal")


def _waypoints(ax, mission, frame) -> None:
    pts = [(it.x / 1e7, it.y / 1e7, it.seq) for it in mission.items
           if it.is_global and it.command in (16, 22) and it.seq > 0]
    if not pts:
        return
    lat = np.array([p[0] for p in pts])
    lon = np.array([p[1] for p in pts])
    x, y, _ = frame.geodetic_to_enu(lat, lon, 0.0)
    ax.plot(x, y, "s", color="k", markersize=5, zorder=8, label="mission waypoints")
    for xi, yi, p in zip(x, y, pts, strict=True):
        ax.annotate(str(p[2]), (xi, yi), textcoords="offset points", xytext=(4, 4),
                    fontsize=7, zorder=9)


def _finish(ax, om, title: str) -> None:
    minx, miny, maxx, maxy = om.area.bounds
    ax.set_xlim(minx, maxx)
    ax.set_ylim(miny, maxy)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    sec = ax.secondary_xaxis("top", functions=(lambda m: m / 0.3048, lambda f: f * 0.3048))
    sec.set_xlabel("east (ft)")
    add_scale_bar(ax)
    add_north_arrow(ax)
    ax.set_title(title, fontsize=10)
    # below the axes, never over the route (saved with bbox_inches="tight")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=4, fontsize=7,
              framealpha=0.9)


def plot_plan(path: Path, om, *, seed, trajectory=None, mission=None, title: str = "") -> None:
    """Map with obstacles, corridor, seed and optimal paths and waypoints → PNG."""
    fig, ax = plt.subplots(figsize=(12, 6.8), dpi=110)
    draw_obstacles(ax, om)
    _draw_corridor(ax, seed)
    _draw_seed(ax, seed, style="--")
    if trajectory is not None:
        verified = trajectory.verification.verified
        ax.plot(trajectory.x_m, trajectory.y_m, "-", color="#1f3fb4", linewidth=2.0, zorder=6,
                label=f"optimal ({trajectory.objective_s:.1f} s, "
                f"{'verified' if verified else 'NOT verified'})")
    if mission is not None:
        _waypoints(ax, mission, om.frame)
    _endpoints(ax, seed)
    _finish(ax, om, title)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def plot_seed_figure(path: Path, om, seed, *, title: str) -> None:
    """Paper Figs. 6 / 9: the seed (Dubins-like) path, its clearance circles and corridor."""
    fig, ax = plt.subplots(figsize=(12, 6.8), dpi=110)
    draw_obstacles(ax, om)
    _draw_corridor(ax, seed)
    _draw_seed(ax, seed, circles=True)
    _endpoints(ax, seed)
    _finish(ax, om, title)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def plot_optimal_figure(path: Path, om, seed, trajectory, *, title: str) -> None:
    """Paper Figs. 7 / 10: the optimal path (collocated points) over its seed (dashed)."""
    fig, ax = plt.subplots(figsize=(12, 6.8), dpi=110)
    draw_obstacles(ax, om)
    _draw_corridor(ax, seed)
    _draw_seed(ax, seed, style="--", label=f"seed (R = {seed.radius_m:.1f} m)")
    ax.plot(trajectory.x_m, trajectory.y_m, "-", color="#1f3fb4", linewidth=1.6, zorder=6,
            label=f"optimal trajectory ({trajectory.objective_s:.1f} s)")
    nodes = getattr(trajectory, "nodes_xy_m", None)
    if nodes is not None:
        ax.plot(nodes[:, 0], nodes[:, 1], "*", color="#1f3fb4", markersize=4, zorder=6,
                label="collocation points")
    _endpoints(ax, seed)
    _finish(ax, om, title)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
