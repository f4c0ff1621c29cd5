"""``replay.png``: planned versus flown — the map with obstacles, corridor, planned and flown
tracks, and the cross-track error along the route. Without a plan: the flown track alone.

North up, equal aspect, ENU metres (the plan's frame, or one at the track's first sample).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from gcs_planner.frames import LocalFrame  # noqa: E402
from gcs_planner.replay.conformance import (  # noqa: E402
    ConformanceReport,
    FlownTrack,
    PlannedRoute,
)


def _decorate(ax) -> None:
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    try:  # the shared helpers, once the maps work provides them
        from gcs_planner.figures.common import add_north_arrow, add_scale_bar

        add_scale_bar(ax)
        add_north_arrow(ax)
    except (ImportError, AttributeError, TypeError, ValueError):
        ax.annotate("N", xy=(0.97, 0.95), xytext=(0.97, 0.85), xycoords="axes fraction",
                    ha="center", arrowprops={"arrowstyle": "-|>", "color": "k"}, fontsize=9)
    ax.grid(True, linewidth=0.3, alpha=0.5)
    ax.legend(loc="best", fontsize=7, framealpha=0.9)


def _polys(ax, polys, *, face: str, edge: str, label: str, alpha: float, z: int) -> None:
    for k, poly in enumerate(polys):
        for part in getattr(poly, "geoms", [poly]):
            if part.geom_type != "Polygon" or part.is_empty:
                continue
            ax.add_patch(MplPolygon(np.asarray(part.exterior.coords)[:, :2], closed=True,
                                    facecolor=face, edgecolor=edge, linewidth=0.5, alpha=alpha,
                                    zorder=z, label=label if k == 0 else None))


def plot_conformance(path: Path, route: PlannedRoute, report: ConformanceReport,
                     track: FlownTrack, *, title: str = "") -> None:
    """Map (planned, flown, obstacles, corridor) and cross-track error along the route -> PNG."""
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 6), dpi=110,
                                  gridspec_kw={"width_ratios": [1.4, 1]})
    _polys(ax, route.corridor, face="#fde9a8", edge="#9a7b1c", label="planned corridor",
           alpha=0.6, z=1)
    _polys(ax, route.obstacles, face="#7f7f7f", edge="#404040", label="obstacles", alpha=0.8,
           z=2)
    x, y, _ = route.frame.geodetic_to_enu(track.lat_deg, track.lon_deg, 0.0)
    ax.plot(x, y, "-", color="#bbbbbb", linewidth=0.8, zorder=3, label="flown (whole log)")
    ax.plot(route.x_m, route.y_m, "--", color="#1f3fb4", linewidth=1.8, zorder=4,
            label=f"planned ({route.duration_s:.1f} s)")
    ax.plot(report.x_m, report.y_m, "-", color="#d62728", linewidth=1.4, zorder=5,
            label=f"flown along route ({report.flown_duration_s:.1f} s)")
    ax.plot(route.x_m[0], route.y_m[0], "o", color="#2ca02c", zorder=6, label="start")
    ax.plot(route.x_m[-1], route.y_m[-1], "s", color="#2ca02c", zorder=6, label="goal")
    pad = 0.1 * max(np.ptp(route.x_m), np.ptp(route.y_m), 20.0)
    ax.set_xlim(min(route.x_m.min(), report.x_m.min()) - pad,
                max(route.x_m.max(), report.x_m.max()) + pad)
    ax.set_ylim(min(route.y_m.min(), report.y_m.min()) - pad,
                max(route.y_m.max(), report.y_m.max()) + pad)
    ax.set_title(title or "planned vs flown", fontsize=10)
    _decorate(ax)

    ax2.plot(report.along_track_m, report.cross_track_m, "-", color="#d62728", linewidth=1.0,
             label="cross-track error")
    ax2.axhline(report.cross_track_p95_m, color="#444444", linestyle=":", linewidth=0.8,
                label=f"95th percentile {report.cross_track_p95_m:.1f} m")
    if route.clearance_m is not None:
        ax2.axhline(route.clearance_m, color="#1f3fb4", linestyle="--", linewidth=0.8,
                    label=f"planned clearance {route.clearance_m:.1f} m")
    ax2.set_xlabel("distance along planned route (m)")
    ax2.set_ylabel("cross-track error (m)")
    obs = ("n/a" if report.min_obstacle_distance_m is None
           else f"{report.min_obstacle_distance_m:.1f} m")
    ax2.set_title(f"max {report.cross_track_max_m:.1f} m, rms {report.cross_track_rms_m:.1f} m;"
                  f" min obstacle distance {obs}", fontsize=9)
    ax2.grid(True, linewidth=0.3, alpha=0.5)
    ax2.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def plot_track(path: Path, track: FlownTrack, *, title: str = "") -> None:
    """The flown track alone, in ENU metres about its first sample, coloured by time -> PNG."""
    frame = LocalFrame(float(track.lat_deg[0]), float(track.lon_deg[0]))
    x, y, _ = frame.geodetic_to_enu(track.lat_deg, track.lon_deg, 0.0)
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    ax.plot(x, y, "-", color="#bbbbbb", linewidth=0.8, zorder=1)
    sc = ax.scatter(x, y, c=track.t_s, s=4, cmap="viridis", zorder=2, label="flown")
    fig.colorbar(sc, ax=ax, label="time from log start (s)")
    ax.plot(x[0], y[0], "o", color="#2ca02c", label="first sample")
    ax.set_title(title or f"flown track, system {track.system}", fontsize=10)
    _decorate(ax)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
