"""Named presets: the paper's Chicago query and vehicle (group-1 SUAS) limits.

Core module: plain values only.  The origin of the Chicago area is chosen in
``geodata/README.md`` (the south-west corner of the paper's 5600 × 2800 ft area).

Paper constants (Zollars et al., paper units → SI), the project's record of them:

====================================================  =========================  ======================
quantity                                              paper                      SI
====================================================  =========================  ======================
map area (downtown Chicago)                           5600 × 2800 ft             1706.9 × 853.4 m
altitude cap / obstacle cut-off                       600 ft AGL / > 550 ft      182.9 m / 167.6 m
start, goal (local, origin at the area's SW corner)   (200, 200), (2630, 2650) ft (61.0, 61.0), (801.6, 807.7) m
max speed, turn-rate limit                            30 ft/s, 25 deg/s          9.144 m/s, 0.4363 rad/s
turn radius at max speed                              68 ft                      20.96 m
min speed, turn radius at min speed                   10 ft/s, 22.9 ft           3.048 m/s, 6.99 m
heading-acceleration limit u₁ (ψ)                     1 deg/s²                   0.01745 rad/s²
speed-rate limit u₂ (a)                               2 ft/s²                    0.6096 m/s²
====================================================  =========================  ======================

The paper's Table 2 (what the demo prints beside ours): Triplanner at R = 68 ft 134 s in 4.07 ms,
GPOPS-II 129.9 s in 2.12 s (heading scenario); Triplanner at R = 22.9 ft flown at 10 ft/s 364 s in
10.4 ms, GPOPS-II 120.4 s in 2.9 s (speed scenario).

Typos of the paper fixed in the implementation (``trajectory/problem.py``, ``sim/dynamics.py``):
eq. 17 means θ̇ = ω (the heading-rate state) and eq. 18 ω̇ = u₁ (ψ); eqs. 20–21 are the time
derivatives α̇₁, α̇₂; eq. 33 bounds 0 ≤ α₁, α₂, α₃ ≤ 1; eq. 35's |θ| ≤ π is replaced by a
continuous (unwrapped) heading with a wide bound, wrapped only at the output edge; eq. 40's
phase linkage maps the barycentric part through the shared edge (the same Cartesian point, the
weight of the vertex opposite that edge zero), as the paper's Figure 4 describes.
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs_planner.units import deg_to_rad, ft_to_m


@dataclass(frozen=True)
class AreaPreset:
    """A rectangular area of interest whose south-west corner is the ENU origin."""

    name: str
    map_file: str               #: file name in the package data folder gcs_planner/geodata/
    origin_lat_deg: float       #: south-west corner of the area
    origin_lon_deg: float
    width_m: float              #: east-west extent
    height_m: float             #: north-south extent
    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    alt_cap_m: float
    vertical_margin_m: float


#: The paper's query (module docstring): 5600 × 2800 ft area, start (200, 200) ft,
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

#: The paper's group-1 SUAS limits (the constants in the module docstring), SI.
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
