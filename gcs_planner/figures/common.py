"""Shared map-figure helpers: north-up, equal-aspect ENU axes with scale bar and north arrow.

Every map figure of the project uses these so they look alike: axis labels ``east (m)`` /
``north (m)``, an optional feet axis on top, obstacles as grey polygons with a dark outline.
The Agg backend is selected on import (no display needed).
"""

from __future__ import annotations

import math
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import FancyArrow, Rectangle  # noqa: E402

from gcs_planner.units import M_PER_FT  # noqa: E402

OBSTACLE_FACE = "#8c8c8c"
OBSTACLE_EDGE = "#262626"
AREA_EDGE = "#1f3fb4"


def new_map_axes(
    *, area_bounds_m: tuple[float, float, float, float] | None = None,
    figsize: tuple[float, float] | None = None, dpi: int = 110, feet_axis: bool = True,
    title: str | None = None,
) -> tuple[Figure, Axes]:
    """A figure and north-up, equal-aspect ENU axes.

    Parameters
    ----------
    area_bounds_m : (minx, miny, maxx, maxy), optional
        Limits in ENU m (a 3 % margin is added); also sets a figure size of matching aspect.
    figsize : (w, h) inches, optional
    dpi : int
    feet_axis : bool
        Add a secondary ``east (ft)`` axis on top.
    title : str, optional
    """
    if figsize is None:
        figsize = (11.0, 6.5)
        if area_bounds_m is not None:
            w = area_bounds_m[2] - area_bounds_m[0]
            h = area_bounds_m[3] - area_bounds_m[1]
            aspect = h / w if w > 0 else 1.0
            figsize = (11.0, float(np.clip(11.0 * aspect * 0.92 + 1.4, 4.5, 11.0)))
    fig, ax = plt.subplots(figsize=figsize, dpi=dpi)
    style_map_axes(ax, feet_axis=feet_axis)
    if area_bounds_m is not None:
        minx, miny, maxx, maxy = area_bounds_m
        mx, my = 0.03 * (maxx - minx), 0.03 * (maxy - miny)
        ax.set_xlim(minx - mx, maxx + mx)
        ax.set_ylim(miny - my, maxy + my)
    if title:
        ax.set_title(title, fontsize=11)
    return fig, ax


def style_map_axes(ax: Axes, *, feet_axis: bool = True) -> None:
    """Equal aspect, ``east (m)`` / ``north (m)`` labels, light grid, optional feet axis."""
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, color="#dddddd", linewidth=0.5, zorder=0)
    ax.set_axisbelow(True)
    if feet_axis:
        sec = ax.secondary_xaxis("top", functions=(lambda m: m / M_PER_FT,
                                                   lambda f: f * M_PER_FT))
        sec.set_xlabel("east (ft)")


def draw_obstacles(
    ax: Axes, obstacle_map: Any, *, facecolor: str | None = OBSTACLE_FACE,
    edgecolor: str = OBSTACLE_EDGE, linewidth: float = 0.8, label: str | None = None,
    zorder: float = 2, show_area: bool = True,
) -> PolyCollection | None:
    """Draw an ObstacleMap's obstacles (and its area box) in ENU m.

    ``facecolor=None`` draws outlines only.  The legend entry defaults to
    ``"obstacles (> <cutoff> m)"``.
    """
    verts = [np.asarray(p.exterior.coords) for p in obstacle_map.obstacles]
    coll = None
    if label is None:
        cutoff = getattr(obstacle_map, "cutoff_m", None)
        label = "obstacles" if cutoff is None else (
            f"obstacles (> {cutoff:.1f} m / {cutoff / M_PER_FT:.0f} ft)")
    if verts:
        coll = PolyCollection(
            verts, facecolors=facecolor if facecolor is not None else "none",
            edgecolors=edgecolor, linewidths=linewidth, zorder=zorder, label=label)
        ax.add_collection(coll)
        ax.autoscale_view()
    if show_area:
        draw_area(ax, obstacle_map.area)
    return coll


def draw_area(ax: Axes, area: Any, *, label: str = "area of interest") -> None:
    """The area-of-interest outline (dashed)."""
    xy = np.asarray(area.exterior.coords)
    ax.plot(xy[:, 0], xy[:, 1], linestyle="--", color=AREA_EDGE, linewidth=1.2, zorder=3,
            label=label)


def _nice_length(target: float) -> float:
    if target <= 0:
        return 1.0
    exp = 10 ** math.floor(math.log10(target))
    for m in (5, 2, 1):
        if m * exp <= target:
            return m * exp
    return exp


def add_scale_bar(ax: Axes, *, length_m: float | None = None, loc: str = "lower right") -> None:
    """A scale bar in metres (about a fifth of the axis width), with its length in ft."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    w, h = x1 - x0, y1 - y0
    length = length_m or _nice_length(w / 5.0)
    if loc == "lower right":
        bx, by = x1 - 0.04 * w - length, y0 + 0.05 * h
    else:
        bx, by = x0 + 0.04 * w, y0 + 0.05 * h
    ax.add_patch(Rectangle((bx - 0.01 * w, by - 0.025 * h), length + 0.02 * w, 0.085 * h,
                           facecolor="white", edgecolor="none", alpha=0.8, zorder=9))
    ax.plot([bx, bx + length], [by, by], color="k", linewidth=3, solid_capstyle="butt",
            zorder=10)
    ax.text(bx + length / 2, by + 0.012 * h,
            f"{length:g} m ({length / M_PER_FT:.0f} ft)", ha="center", va="bottom",
            fontsize=8, zorder=10)


def add_north_arrow(ax: Axes, *, loc: tuple[float, float] = (0.965, 0.79)) -> None:
    """A north arrow (``N``) in axes coordinates (north is +y)."""
    x, y = loc
    ax.add_patch(Rectangle((x - 0.025, y - 0.015), 0.05, 0.17, transform=ax.transAxes,
                           facecolor="white", edgecolor="#999999", linewidth=0.5, alpha=0.9,
                           zorder=9))
    ax.add_patch(FancyArrow(x, y, 0.0, 0.09, width=0.008, head_width=0.025,
                            head_length=0.035, length_includes_head=True,
                            transform=ax.transAxes, color="k", zorder=10))
    ax.text(x, y + 0.10, "N", transform=ax.transAxes, ha="center", va="bottom",
            fontsize=11, fontweight="bold", zorder=10)
