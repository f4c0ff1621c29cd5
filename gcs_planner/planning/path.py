"""Seed path types: line and arc elements, corridor triangles, samples, and the SeedPath result.

All positions are ENU metres, headings radians counter-clockwise from +x (east), curvature
1/m (positive turning left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs_planner.enums import SearchMode
from gcs_planner.errors import ConfigError

__all__ = [
    "ArcElement",
    "CorridorTriangle",
    "LineElement",
    "PathSamples",
    "SearchMode",
    "SeedPath",
]


def _pt(v) -> tuple[float, float]:
    x, y = float(v[0]), float(v[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigError(f"point must be finite, got {v!r}")
    return (x, y)


@dataclass(frozen=True)
class LineElement:
    """A straight tangent segment from ``start_m`` to ``end_m`` (ENU m)."""

    start_m: tuple[float, float]
    end_m: tuple[float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_m", _pt(self.start_m))
        object.__setattr__(self, "end_m", _pt(self.end_m))

    @property
    def length_m(self) -> float:
        """Length (m)."""
        return math.hypot(self.end_m[0] - self.start_m[0], self.end_m[1] - self.start_m[1])

    @property
    def heading_rad(self) -> float:
        """Heading (rad, CCW from east)."""
        return math.atan2(self.end_m[1] - self.start_m[1], self.end_m[0] - self.start_m[0])

    def point_at(self, s_m: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """x, y, heading, curvature at arc lengths ``s_m`` from the element start."""
        L = self.length_m
        f = np.asarray(s_m, float) / L if L > 0 else np.zeros_like(s_m, dtype=float)
        x = self.start_m[0] + f * (self.end_m[0] - self.start_m[0])
        y = self.start_m[1] + f * (self.end_m[1] - self.start_m[1])
        return x, y, np.full_like(x, self.heading_rad), np.zeros_like(x)


@dataclass(frozen=True)
class ArcElement:
    """An arc of radius ``radius_m`` around ``center_m`` (an obstacle vertex), ENU m.

    ``start_angle_rad`` is the polar angle of the arc's first point about the centre;
    ``sweep_rad`` is signed (positive counter-clockwise = left turn).
    """

    center_m: tuple[float, float]
    radius_m: float
    start_angle_rad: float
    sweep_rad: float
    vertex_index: int = -1

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", _pt(self.center_m))
        if not (self.radius_m > 0 and math.isfinite(self.radius_m)):
            raise ConfigError(f"ArcElement.radius_m must be > 0, got {self.radius_m!r}")
        if not (math.isfinite(self.sweep_rad) and abs(self.sweep_rad) < 2 * math.pi):
            raise ConfigError(f"ArcElement.sweep_rad must be in (-2π, 2π), got {self.sweep_rad!r}")

    @property
    def length_m(self) -> float:
        """Arc length (m)."""
        return self.radius_m * abs(self.sweep_rad)

    def _at_angle(self, phi: float) -> tuple[float, float]:
        return (
            self.center_m[0] + self.radius_m * math.cos(phi),
            self.center_m[1] + self.radius_m * math.sin(phi),
        )

    @property
    def start_m(self) -> tuple[float, float]:
        """First point (ENU m)."""
        return self._at_angle(self.start_angle_rad)

    @property
    def end_m(self) -> tuple[float, float]:
        """Last point (ENU m)."""
        return self._at_angle(self.start_angle_rad + self.sweep_rad)

    def point_at(self, s_m: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """x, y, heading, curvature at arc lengths ``s_m`` from the element start."""
        sgn = 1.0 if self.sweep_rad >= 0 else -1.0
        phi = self.start_angle_rad + sgn * np.asarray(s_m, float) / self.radius_m
        x = self.center_m[0] + self.radius_m * np.cos(phi)
        y = self.center_m[1] + self.radius_m * np.sin(phi)
        return x, y, phi + sgn * math.pi / 2.0, np.full_like(x, sgn / self.radius_m)


@dataclass(frozen=True)
class CorridorTriangle:
    """One corridor triangle (a phase of the optimal-control step).

    ``vertices_m`` is (3, 2) ENU m, counter-clockwise; ``entry_edge`` / ``exit_edge`` are
    vertex-index pairs into ``vertices_m`` (``None`` in the start / goal triangle).
    ``index`` is the triangle's index in the :class:`NavMesh`.
    """

    index: int
    vertices_m: NDArray[np.float64]
    entry_edge: tuple[int, int] | None
    exit_edge: tuple[int, int] | None

    def __post_init__(self) -> None:
        v = self.vertices_m
        if not (isinstance(v, np.ndarray) and v.dtype == np.float64 and not v.flags.writeable):
            v = np.array(v, dtype=np.float64)
            v.setflags(write=False)
            object.__setattr__(self, "vertices_m", v)
        if v.shape != (3, 2):
            raise ConfigError(f"CorridorTriangle.vertices_m must be (3, 2), got {v.shape}")

    def contains(self, x: float, y: float, tol_m: float = 1e-6) -> bool:
        """True if (x, y) lies in the triangle (within ``tol_m``)."""
        v = self.vertices_m
        for i in range(3):
            a, b = v[i], v[(i + 1) % 3]
            ex, ey = b[0] - a[0], b[1] - a[1]
            L = math.hypot(ex, ey)
            if (ex * (y - a[1]) - ey * (x - a[0])) / L < -tol_m:
                return False
        return True


@dataclass(frozen=True)
class PathSamples:
    """Samples along a path: arc length (m), position (ENU m), heading (rad, unwrapped),
    curvature (1/m, positive left)."""

    s_m: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    heading_rad: NDArray[np.float64]
    curvature_1_m: NDArray[np.float64]


@dataclass(frozen=True)
class SeedPath:
    """A Dubins-like seed path with clearance ``radius_m`` and its search corridor.

    Attributes
    ----------
    start_xy_m, goal_xy_m : tuple of float
        Exact end points (ENU m).
    radius_m : float
        Clearance radius (m): the distance kept from every obstacle and the area boundary, and
        the radius of every arc.
    elements : tuple of LineElement | ArcElement
        Tangent-continuous elements from start to goal.
    length_m : float
        Total length (m).
    corridor : tuple of CorridorTriangle
        The channel, in order; consecutive triangles share an edge; the path lies in its union.
    query_time_s : float
        Wall time of the query (s).
    mode : SearchMode
        The search mode used.
    """

    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    radius_m: float
    elements: tuple[LineElement | ArcElement, ...]
    length_m: float
    corridor: tuple[CorridorTriangle, ...]
    query_time_s: float
    mode: SearchMode
    min_clearance_m: float = field(default=float("nan"))

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_xy_m", _pt(self.start_xy_m))
        object.__setattr__(self, "goal_xy_m", _pt(self.goal_xy_m))
        if not (self.radius_m > 0 and math.isfinite(self.radius_m)):
            raise ConfigError(f"SeedPath.radius_m must be > 0, got {self.radius_m!r}")
        if not self.corridor:
            raise ConfigError("SeedPath.corridor must hold at least one triangle")
        if not isinstance(self.mode, SearchMode):
            raise ConfigError(f"SeedPath.mode must be a SearchMode, got {self.mode!r}")

    def sample(self, spacing_m: float) -> PathSamples:
        """Samples every ``spacing_m`` metres or closer, including every element's end points.

        Raises
        ------
        ConfigError
            If ``spacing_m`` is not positive.
        """
        if not (spacing_m > 0 and math.isfinite(spacing_m)):
            raise ConfigError(f"spacing_m must be > 0, got {spacing_m!r}")
        s_all, x_all, y_all, h_all, k_all = [], [], [], [], []
        s0 = 0.0
        for i, el in enumerate(self.elements):
            L = el.length_m
            n = max(1, int(math.ceil(L / spacing_m)))
            s = np.linspace(0.0, L, n + 1)
            if i > 0:
                s = s[1:]
            x, y, h, k = el.point_at(s)
            s_all.append(s + s0)
            x_all.append(x)
            y_all.append(y)
            h_all.append(h)
            k_all.append(k)
            s0 += L
        if not s_all:
            x0, y0 = self.start_xy_m
            z = np.zeros(1)
            return PathSamples(z, z + x0, z + y0, z, z.copy())
        heading = np.unwrap(np.concatenate(h_all))
        return PathSamples(
            np.concatenate(s_all), np.concatenate(x_all), np.concatenate(y_all),
            heading, np.concatenate(k_all),
        )

    def corridor_index_at(self, x: float, y: float, tol_m: float = 1e-6) -> int:
        """Position in ``corridor`` of the first triangle containing (x, y), or -1."""
        for i, tri in enumerate(self.corridor):
            if tri.contains(x, y, tol_m):
                return i
        return -1
