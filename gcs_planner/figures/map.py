"""``map show``: every building coloured by height, the obstacles outlined, the area box."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from mpl_toolkits.axes_grid1 import make_axes_locatable  # noqa: E402

from gcs_planner.figures.common import (  # noqa: E402
    add_north_arrow,
    add_scale_bar,
    draw_area,
    new_map_axes,
)
from gcs_planner.maps import CityMap, ObstacleMap, to_enu  # noqa: E402
from gcs_planner.units import M_PER_FT  # noqa: E402


def _rings(geom: Any) -> list[np.ndarray]:
    parts = getattr(geom, "geoms", [geom])
    return [np.asarray(p.exterior.coords)[:, :2] for p in parts if not p.is_empty]


def plot_city_map(
    path: str | Path, city: CityMap, obstacle_map: ObstacleMap, *,
    level_height_m: float = 4.0, title: str | None = None,
    markers: Sequence[tuple[tuple[float, float], str]] = (),
) -> Path:
    """Write the map figure (PNG) and return its path.

    Buildings are filled by height (colour bar ``height (m)``; unknown heights hatched grey),
    obstacles above the cut-off outlined in red, the area of interest dashed blue.
    """
    om = obstacle_map
    frame = om.frame
    known_v, known_h, unknown_v = [], [], []
    for b in city.buildings:
        rings = _rings(to_enu(b.footprint_lonlat, frame))
        h = b.height.resolve_m(level_height_m)
        if h is None:
            unknown_v.extend(rings)
        else:
            known_v.extend(rings)
            known_h.extend([h] * len(rings))
    minx, miny, maxx, maxy = om.area.bounds
    fig, ax = new_map_axes(area_bounds_m=(minx, miny, maxx, maxy))
    handles = []
    if known_v:
        hs = np.asarray(known_h)
        vmax = max(float(hs.max()), om.cutoff_m * 1.2)
        coll = PolyCollection(known_v, array=hs, cmap="viridis", clim=(0.0, vmax),
                              edgecolors="#444444", linewidths=0.25, zorder=2)
        ax.add_collection(coll)
        cax = make_axes_locatable(ax).append_axes("right", size="2%", pad=0.12)
        cbar = fig.colorbar(coll, cax=cax)
        cbar.set_label("height (m)")
        cbar.ax.axhline(om.cutoff_m, color="#d62728", linewidth=2)
    if unknown_v:
        ax.add_collection(PolyCollection(unknown_v, facecolors="#dddddd", edgecolors="#777777",
                                         hatch="///", linewidths=0.3, zorder=2))
        handles.append(Patch(facecolor="#dddddd", edgecolor="#777777", hatch="///",
                             label=f"unknown height ({len(unknown_v)})"))
    if om.obstacles:
        ax.add_collection(PolyCollection(
            [np.asarray(p.exterior.coords) for p in om.obstacles], facecolors="none",
            edgecolors="#d62728", linewidths=1.4, zorder=4))
    handles.append(Patch(facecolor="none", edgecolor="#d62728", linewidth=1.4,
                         label=f"obstacle > {om.cutoff_m:.1f} m ({om.cutoff_m / M_PER_FT:.0f} ft)"
                               f": {len(om.obstacles)}"))
    draw_area(ax, om.area)
    handles.append(ax.get_lines()[-1])
    for (mxy, mlabel), colour in zip(markers, ("#2ca02c", "#d62728", "#ff7f0e", "#9467bd"), strict=False):
        handles.append(ax.plot(*mxy, marker="*", markersize=15, color=colour,
                               markeredgecolor="k", linestyle="none", zorder=6,
                               label=mlabel)[0])
    mx, my = 0.03 * (maxx - minx), 0.03 * (maxy - miny)
    ax.set_xlim(minx - mx, maxx + mx)
    ax.set_ylim(miny - my, maxy + my)
    add_scale_bar(ax)
    add_north_arrow(ax)
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.9)
    lat0, lon0 = frame.origin_lat_deg, frame.origin_lon_deg
    name = title or f"{Path(city.path).name if city.path else 'city map'}"
    ax.set_title(f"{name}: {len(city.buildings)} buildings — ENU origin "
                 f"{lat0:.5f}°, {lon0:.5f}°", fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out
