"""Named presets: the paper's Chicago query and vehicle (group-1 SUAS) limits.

Core module: plain values only.  The origin of the Chicago area is chosen in
``geodata/README.md`` (the south-west corner of the paper's 5600 × 2800 ft area).
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs_planner.units import deg_to_rad, ft_to_m


@dataclass(frozen=True)
class AreaPreset:
    """A rectangular area of interest whose south-west corner is the ENU origin."""

    name: str
    map_file: str               #: path relative to the repository's geodata/ folder
    origin_lat_deg: float       #: south-west corner of the area
    origin_lon_deg: float
    width_m: float              #: east-west extent
    height_m: float             #: north-south extent
    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    alt_cap_m: float
    vertical_margin_m: float


#: The paper's query (PAPER-NOTES.md): 5600 × 2800 ft area, start (200, 200) ft,
#: goal (2630, 2650) ft, 600 ft cap, buildings above 550 ft are obstacles.
#: origin_lat_deg / origin_lon_deg are set by the map work (see geodata/README.md).
CHICAGO_PAPER = AreaPreset(
    name="chicago-paper",
    map_file="chicago_loop.geojson",
    # SW corner chosen in geodata/README.md: on the west bank of the river at Monroe/Canal, so
    # the start-goal line crosses the Wacker Drive towers (Franklin Center, 111/71 S Wacker,
    # One N Wacker, Chase, Daley ...) and a route must thread between them.
    origin_lat_deg=41.87990,
    origin_lon_deg=-87.63795,
    width_m=ft_to_m(5600.0),
    height_m=ft_to_m(2800.0),
    start_xy_m=(ft_to_m(200.0), ft_to_m(200.0)),
    goal_xy_m=(ft_to_m(2630.0), ft_to_m(2650.0)),
    alt_cap_m=ft_to_m(600.0),
    vertical_margin_m=ft_to_m(50.0),
)

#: The paper's group-1 SUAS limits (PAPER-NOTES.md, "Constants"), SI.
PAPER_SPEED_MAX_M_S = ft_to_m(30.0)
PAPER_SPEED_MIN_M_S = ft_to_m(10.0)
PAPER_TURN_RATE_MAX_RAD_S = deg_to_rad(25.0)
PAPER_HEADING_ACCEL_MAX_RAD_S2 = deg_to_rad(1.0)
PAPER_ACCEL_MAX_M_S2 = ft_to_m(2.0)
#: Seed radii the paper used: R = v/ω at max speed (68 ft) and the min-speed radius (22.9 ft).
PAPER_RADIUS_MAX_SPEED_M = PAPER_SPEED_MAX_M_S / PAPER_TURN_RATE_MAX_RAD_S
PAPER_RADIUS_MIN_SPEED_M = PAPER_SPEED_MIN_M_S / PAPER_TURN_RATE_MAX_RAD_S


def geodata_dir():
    """The embedded maps' folder: package data ``gcs_planner/geodata/``, found with
    :mod:`importlib.resources` (an installed wheel has it too)."""
    from importlib.resources import files
    from pathlib import Path

    return Path(str(files("gcs_planner").joinpath("geodata")))
