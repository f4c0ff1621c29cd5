"""The plan artifact: :class:`PlanBundle`, one frozen record of everything a plan is.

The pipeline (:func:`gcs_planner.service.pipeline.run_plan`) builds a bundle; the CLI summary,
the demo, the daemon's store, ``upload``, ``fly`` and the replay conformance read its
attributes.  :meth:`PlanBundle.uploadable` is the one rule "a trajectory that failed
verification is never uploaded".  :mod:`gcs_planner.plan.files` writes a bundle to a plan
directory and reads it back; nothing else knows the directory's layout or ``plan.json``.

Every quantity is SI, positions are ENU metres in :attr:`PlanBundle.frame` (and lat/lon in
degrees where named so).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from gcs_planner.enums import SearchMode
from gcs_planner.errors import InputError, VerificationFailed
from gcs_planner.frames import LocalFrame
from gcs_planner.mission.items import Firmware, MissionPlan, VehicleKind
from gcs_planner.plan.status import Method, PlanStatus
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.result import TrajectorySamples
from gcs_planner.vehicle import VehicleProfile

#: plan.json schema version this package writes (1 = files without ``schema_version``).
SCHEMA_VERSION = 2


class MissionSource(Enum):
    """Which trajectory the mission was built from."""

    OPTIMAL = "optimal"
    SEED = "seed"


def _finite_or_none(value: Any, name: str) -> float | None:
    if value is None:
        return None
    v = float(value)
    if math.isnan(v):
        return None
    return v


@dataclass(frozen=True)
class PlanPoint:
    """A start or goal as planned: geodetic degrees and ENU metres in the plan's frame."""

    lat_deg: float
    lon_deg: float
    x_m: float
    y_m: float

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "x_m", "y_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InputError(f"PlanPoint.{name}: expected a finite number, got {v!r}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise InputError(f"PlanPoint.lat_deg: expected -90..90, got {self.lat_deg!r}")

    @property
    def xy_m(self) -> tuple[float, float]:
        return (self.x_m, self.y_m)


@dataclass(frozen=True)
class PlanQuery:
    """What was asked: the request as resolved by the pipeline (SI; enums, never strings).

    Fields are ``None`` only in bundles read from an old or partial ``plan.json``.
    """

    method: Method | None = None
    scenario: Scenario | None = None
    search: SearchMode | None = None
    firmware: Firmware | None = None
    vehicle: VehicleKind | None = None
    preset: str | None = None
    map_path: str | None = None
    start: PlanPoint | None = None
    goal: PlanPoint | None = None
    alt_cap_m: float | None = None
    cruise_alt_rel_home_m: float | None = None
    obstacle_cutoff_m: float | None = None
    safety_margin_m: float = 0.0
    #: mission end: "rtl", "land" or "loiter" (None: an old plan.json, which loitered)
    end_action: str | None = None
    #: geofence: "route", "all" or "none" (None: an old plan.json, which fenced every obstacle)
    fence_mode: str | None = None

    @property
    def margin_note(self) -> str:
        """``margin 5 m``, or ``margin 0 m (paper setting; not for flight)``."""
        if self.safety_margin_m <= 0:
            return "margin 0 m (paper setting; not for flight)"
        return f"margin {self.safety_margin_m:g} m"

    def __post_init__(self) -> None:
        checks = (("method", Method), ("scenario", Scenario), ("search", SearchMode),
                  ("firmware", Firmware), ("vehicle", VehicleKind))
        for name, cls in checks:
            v = getattr(self, name)
            if v is not None and not isinstance(v, cls):
                raise InputError(f"PlanQuery.{name}: expected a {cls.__name__}, got {v!r}")
        if not (math.isfinite(self.safety_margin_m) and self.safety_margin_m >= 0):
            raise InputError(f"PlanQuery.safety_margin_m: expected >= 0, got "
                             f"{self.safety_margin_m!r}")


@dataclass(frozen=True)
class DynamicViolation:
    """The worst violation of the vehicle profile by a trajectory: which quantity, by how much.

    ``quantity`` names the limited value (``accel_m_s2``, ``heading_accel_rad_s2``,
    ``turn_rate_rad_s``, ``speed_m_s``); ``value`` is the trajectory's, ``limit`` the profile's,
    both SI; ``t_s`` is when it happens.
    """

    quantity: str
    value: float
    limit: float
    t_s: float

    @property
    def ratio(self) -> float:
        return abs(self.value) / self.limit if self.limit > 0 else math.inf

    def describe(self) -> str:
        return (f"{self.quantity} {self.value:.4g} against a limit of {self.limit:.4g} "
                f"({self.ratio:.1f}x) at t = {self.t_s:.2f} s")


@dataclass(frozen=True)
class SeedSummary:
    """The seed path: clearance radius, length, times (s), query time (ms), corridor size.

    ``objective_s`` is the paper's Triplanner objective: the seed flown at the one speed its
    radius allows.  ``retimed_objective_s`` is the seed re-timed by the guess recipe (max speed
    on straights), the time ``trajectory.csv`` shows for a seed plan.
    ``dynamically_feasible`` is False when that re-timed seed breaks the vehicle profile
    (speed steps, heading-rate jumps); ``worst_violation`` then says where.
    """

    radius_m: float
    length_m: float
    objective_s: float | None = None
    retimed_objective_s: float | None = None
    query_ms: float | None = None
    corridor_triangles: int = 0
    search: SearchMode | None = None
    dynamically_feasible: bool | None = None
    worst_violation: DynamicViolation | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise InputError(f"SeedSummary.radius_m: expected > 0, got {self.radius_m!r}")
        if not (math.isfinite(self.length_m) and self.length_m >= 0):
            raise InputError(f"SeedSummary.length_m: expected >= 0, got {self.length_m!r}")


@dataclass(frozen=True)
class BlendCandidate:
    """One candidate of the speed scenario's corridor blending."""

    label: str
    seed_radius_m: float
    objective_s: float | None = None
    verified: bool | None = None
    solve_time_s: float | None = None
    error: str | None = None


@dataclass(frozen=True)
class OptimalSummary:
    """The optimal-control solve: objective (s), solver figures, compute time (s).

    ``solve_time_s`` is the kept solve's own time; ``compute_time_s`` is the wall time the
    optimal stage took in total (both blended candidates in the speed scenario; equal to
    ``solve_time_s`` otherwise).  With ``blend_parallel`` the second candidate ran in a worker
    process beside the first, so the total is less than the candidates' times summed.
    """

    objective_s: float | None = None
    solve_time_s: float | None = None
    compute_time_s: float | None = None
    iterations: int | None = None
    mesh_refinements: int | None = None
    solver_status: str | None = None
    blend_chosen: str | None = None
    blend_candidates: tuple[BlendCandidate, ...] = ()
    blend_parallel: bool = False


@dataclass(frozen=True)
class PlanVerification:
    """The independent check of the optimal trajectory (SI).

    ``verified`` is True only if the re-integrated path stays within tolerance of the
    collocated one, keeps the safety margin from the original footprints and respects every
    bound.  ``error`` says what failed, in words.
    """

    verified: bool
    max_reintegration_error_m: float | None = None
    min_obstacle_distance_m: float | None = None
    bounds_ok: bool | None = None
    error: str | None = None
    #: the control polynomials checked over whole intervals (between the collocation points
    #: too): the largest change clipping them makes to ω or v within an interval, relative to
    #: that state's limit (bounds hold up to 1e-3), and the largest pointwise excess, relative
    #: to the control's limit
    control_violation_rel: float | None = None
    control_peak_excess_rel: float | None = None


@dataclass(frozen=True)
class PlanBounds:
    """What the optimum's flight time is measured against (s, m).

    ``lower_bound_s``: the shortest obstacle-free path over max speed; no trajectory that
    avoids the obstacles can be faster.  ``corridor_bound_s``: the shortest zero-clearance path
    inside the optimum's corridor over max speed; no trajectory confined to that corridor can be
    faster (it is at least the lower bound).  ``seed_clearance_shortest_length_m``: the exact
    shortest path keeping the seed's clearance radius (not a bound on the optimum, which keeps
    only the safety margin); ``seed_clearance_shortest_s`` is it over max speed.  Where a
    reference was computed over the obstacles nearest the route only (its corner budget:
    ``computation[...]["proven_exact"]`` false), the length is a lower bound of the exact one and
    ``lower_bound_s`` is still a lower bound.
    """

    lower_bound_s: float | None = None
    corridor_bound_s: float | None = None
    seed_clearance_shortest_length_m: float | None = None
    seed_clearance_shortest_s: float | None = None
    #: how each bound was computed, or why it was not (``bounds_computation`` in plan.json):
    #: per key, ``computed``, ``method`` / ``reason``, obstacles and corners used, time
    computation: Mapping[str, Any] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for name in ("lower_bound_s", "corridor_bound_s", "seed_clearance_shortest_length_m",
                     "seed_clearance_shortest_s"):
            object.__setattr__(self, name, _finite_or_none(getattr(self, name), name))
        if self.computation is not None and not isinstance(self.computation, Mapping):
            raise InputError("PlanBounds.computation: expected a mapping")

    @staticmethod
    def gap(objective_s: float | None, bound_s: float | None) -> float | None:
        """``objective / bound - 1`` (a fraction), or None when either is unknown."""
        if objective_s is None or bound_s is None or bound_s <= 0:
            return None
        return float(objective_s) / float(bound_s) - 1.0


@dataclass(frozen=True)
class PlanGeometry:
    """What ``path.geojson`` draws (ENU m): the seed's path (arcs within 1 mm), the kept
    optimum's samples, the corridor triangles in order and the obstacle footprints."""

    seed_xy_m: np.ndarray | None = None
    optimal_xy_m: np.ndarray | None = None
    corridor: tuple[np.ndarray, ...] = ()
    obstacles: tuple[Any, ...] = ()
    obstacle_heights_m: tuple[float | None, ...] = ()


@dataclass(frozen=True)
class PlanSummary:
    """Counts and timings of the plan (s, m)."""

    obstacles_count: int = 0
    mesh_build_s: float | None = None
    mission_items: int = 0
    fence_polygons: int = 0
    fence_items: int = 0
    mission_source: MissionSource | None = None
    files: tuple[str, ...] = ()
    #: what the map gave: features read, buildings, footprints repaired (never shrunk),
    #: buildings without a readable height (plan.json ``map_input``)
    map_input: Mapping[str, Any] | None = None
    #: stage → {time_s, budget_s, status[, reused]} (plan.json ``stages``; service.stages)
    stages: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class PlanRun:
    """The in-memory objects of the run that made a bundle (never written; None when the bundle
    was read from a directory): the seed path(s), the solved trajectory (also when it was
    rejected), the re-timed seed, the obstacle map.  Figures and the demo draw from them."""

    seed: Any = None
    seed_other: Any = None
    trajectory: Any = None
    seed_trajectory: Any = None
    obstacle_map: Any = None


@dataclass(frozen=True)
class PlanBundle:
    """A plan: what was asked, what was found, whether it verified, and what is uploaded.

    Attributes
    ----------
    status : PlanStatus
    query : PlanQuery
        The resolved request.
    profile : VehicleProfile or None
        The vehicle profile the plan was made for (:mod:`gcs_planner.vehicle`).
    limits : VehicleLimits or None
        The optimal-control bounds the plan used (the profile's, unless a caller overrode them).
    frame : LocalFrame or None
        The ENU frame of every position.
    seed : SeedSummary or None
    optimal : OptimalSummary or None
        None for a seed plan.
    verification : PlanVerification or None
        None for a seed plan (nothing was solved).
    bounds : PlanBounds
    trajectory : TrajectorySamples or None
        The trajectory the mission follows (the optimum when it verified, else the seed).
    mission, fence : MissionPlan or None
    geometry : PlanGeometry or None
    summary : PlanSummary
    other_seed : SeedSummary or None
        The speed scenario's max-speed-radius seed when blending solved from it too.
    error : str or None
        Why the status is not ``ok``.
    run : PlanRun or None
        The run's in-memory objects (not compared, not written).
    schema_version : int
        The plan.json schema the bundle was read from (or will be written with).
    """

    status: PlanStatus
    query: PlanQuery = field(default_factory=PlanQuery)
    profile: VehicleProfile | None = None
    limits: VehicleLimits | None = None
    frame: LocalFrame | None = None
    seed: SeedSummary | None = None
    optimal: OptimalSummary | None = None
    verification: PlanVerification | None = None
    bounds: PlanBounds = field(default_factory=PlanBounds)
    trajectory: TrajectorySamples | None = None
    mission: MissionPlan | None = None
    fence: MissionPlan | None = None
    geometry: PlanGeometry | None = None
    summary: PlanSummary = field(default_factory=PlanSummary)
    other_seed: SeedSummary | None = None
    error: str | None = None
    schema_version: int = SCHEMA_VERSION
    run: PlanRun | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.status, PlanStatus):
            raise InputError(f"PlanBundle.status: expected a PlanStatus, got {self.status!r}")
        if self.profile is not None and not isinstance(self.profile, VehicleProfile):
            raise InputError(f"PlanBundle.profile: expected a VehicleProfile, got "
                             f"{type(self.profile).__name__}")
        if self.limits is not None and not isinstance(self.limits, VehicleLimits):
            raise InputError(f"PlanBundle.limits: expected a VehicleLimits, got "
                             f"{type(self.limits).__name__}")

    # ------------------------------------------------------------------ the rule
    def upload_refusal(self) -> str | None:
        """Why this plan must not be uploaded, or None when it may be (see :meth:`uploadable`)."""
        if self.status is PlanStatus.FAILED:
            return "the plan's status is 'failed'" + (f": {self.error}" if self.error else "")
        if self.status is not PlanStatus.OK:
            reason = (self.verification.error if self.verification else None) or self.error
            return (f"the optimal trajectory is not verified (status {self.status.value!r})"
                    + (f": {reason}" if reason else ""))
        if self.query.method is Method.OPTIMAL or self.optimal is not None:
            if self.verification is None or not self.verification.verified:
                reason = self.verification.error if self.verification else None
                return "the optimal trajectory is not verified" + (f": {reason}" if reason else "")
        return None

    def uploadable(self) -> bool:
        """True when the plan may become a mission on a vehicle: status ``ok`` and, for an
        optimal plan, the trajectory passed the independent verification.  The one home of
        "a trajectory that fails verification is never uploaded"."""
        return self.upload_refusal() is None

    def require_uploadable(self, where: object = "plan") -> None:
        """Raise :class:`VerificationFailed` (exit 5) naming ``where`` unless uploadable."""
        reason = self.upload_refusal()
        if reason is not None:
            raise VerificationFailed(f"{where}: {reason}; refusing to upload",
                                     solver_status=self.optimal.solver_status
                                     if self.optimal else None)

    # ------------------------------------------------------------------ views
    @property
    def exit_code(self) -> int:
        """The CLI's exit code for this plan: 0 when ``ok``, 5 otherwise."""
        return 0 if self.status is PlanStatus.OK else 5

    @property
    def objective_s(self) -> float | None:
        """The optimum's flight time when one was solved, else None."""
        return self.optimal.objective_s if self.optimal is not None else None

    @property
    def gap_to_lower_bound(self) -> float | None:
        """The optimum's ``objective / lower bound - 1`` (fraction)."""
        return PlanBounds.gap(self.objective_s, self.bounds.lower_bound_s)

    @property
    def gap_to_corridor_bound(self) -> float | None:
        """The optimum's ``objective / corridor bound - 1`` (fraction)."""
        return PlanBounds.gap(self.objective_s, self.bounds.corridor_bound_s)

    @property
    def path_clearance_m(self) -> float | None:
        """The flown path's own clearance: the optimum's when it verified, else the seed's."""
        v = self.verification
        if self.status is PlanStatus.OK and v is not None and v.min_obstacle_distance_m is not None:
            return v.min_obstacle_distance_m
        return self.seed.radius_m if self.seed is not None else None
