"""Result types of the trajectory step: :class:`TrajectoryResult` and :class:`SolveProgress`."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.trajectory.limits import Scenario
from gcs_planner.trajectory.verify import Verification

#: Columns of a trajectory's samples, in order (SI, ENU, heading CCW from +x, unwrapped).
ARRAY_FIELDS = ("t_s", "x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s",
                "u_heading_accel_rad_s2", "u_accel_m_s2", "phase")
SAMPLE_FIELDS = ARRAY_FIELDS


def _set_sample_arrays(obj: object, owner: str, *, read_only: bool) -> int:
    """Coerce ``obj``'s :data:`ARRAY_FIELDS` to arrays of one length (``phase`` int, the rest
    float; read-only copies with ``read_only``), check ``t_s`` never decreases; the length."""
    n = len(np.asarray(obj.t_s))
    for name in ARRAY_FIELDS:
        value = getattr(obj, name)
        dtype = int if name == "phase" else float
        arr = np.array(value, dtype=dtype) if read_only else np.asarray(value, dtype=dtype)
        if arr.shape != (n,):
            raise InputError(f"{owner}.{name}: expected shape ({n},), got {arr.shape}")
        if read_only:
            arr.setflags(write=False)
        object.__setattr__(obj, name, arr)
    if n and np.any(np.diff(obj.t_s) < 0):
        raise InputError(f"{owner}.t_s must be non-decreasing")
    return n


@dataclass(frozen=True)
class TrajectorySamples:
    """A trajectory as samples in time (arrays of one length; SI, ENU; read-only): what a plan
    keeps of a :class:`TrajectoryResult` and what ``trajectory.csv`` holds.

    Controls are piecewise: at a control discontinuity two samples share one time, the first
    holding the value before and the second the value after (see ``trajectory.csv`` in the
    README for the interpolation rule).
    """

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    heading_rate_rad_s: np.ndarray
    speed_m_s: np.ndarray
    u_heading_accel_rad_s2: np.ndarray
    u_accel_m_s2: np.ndarray
    phase: np.ndarray

    def __post_init__(self) -> None:
        n = _set_sample_arrays(self, "TrajectorySamples", read_only=True)
        if n < 2:
            raise InputError(f"TrajectorySamples: needs at least two samples, got {n}")

    @classmethod
    def of(cls, traj: object) -> TrajectorySamples:
        """The samples of anything with the :data:`SAMPLE_FIELDS` arrays (a TrajectoryResult)."""
        return cls(**{name: getattr(traj, name) for name in SAMPLE_FIELDS})

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def xy_m(self) -> np.ndarray:
        return np.column_stack([self.x_m, self.y_m])


@dataclass(frozen=True)
class SolveProgress:
    """One progress report of a long solve.

    ``refinement``: mesh pass (0 = initial mesh); ``iteration``: IPOPT iteration in that pass;
    ``objective_s``: current total time; ``infeasibility``: max |constraint violation| (scaled).
    ``label``: which solve (e.g. the blend candidate).
    """

    refinement: int
    iteration: int
    objective_s: float
    infeasibility: float
    label: str = ""

    @property
    def fraction(self) -> float:
        """A rough completion estimate in [0, 1) for progress bars (about 4 passes expected)."""
        return min(0.99, (self.refinement + min(self.iteration, 40) / 40.0) / 4.0)

    def __str__(self) -> str:
        who = f"{self.label}: " if self.label else ""
        return (f"{who}mesh pass {self.refinement}, iteration {self.iteration}: "
                f"objective {self.objective_s:.2f} s, infeasibility {self.infeasibility:.1e}")


@dataclass(frozen=True)
class TrajectoryResult(TrajectorySamples):
    """A solved (or re-timed) trajectory: its :class:`TrajectorySamples` and how it was found.

    Arrays (same length, from :class:`TrajectorySamples`; writable here): ``t_s``, ``x_m``,
    ``y_m``, ``heading_rad``, ``heading_rate_rad_s``, ``speed_m_s``, ``u_heading_accel_rad_s2``,
    ``u_accel_m_s2``, ``phase`` (corridor phase index).
    ``objective_s`` is the total time; ``seed_objective_s`` the seed's time flown at the speed its
    radius allows (the paper's Triplanner objective); ``guess_objective_s`` the re-timed initial
    guess's time; ``lower_bound_s`` the shortest-path bound when known.  ``verification`` is None
    for a seed trajectory (nothing was solved).
    """

    scenario: Scenario
    objective_s: float
    seed_objective_s: float
    solve_time_s: float
    iterations: int
    mesh_refinements: int
    solver_status: str
    verification: Verification | None
    guess_objective_s: float = float("nan")
    lower_bound_s: float | None = None
    method: str = "lgr"
    collocation_points: int = 0
    nlp_variables: int = 0
    build_time_s: float = 0.0
    label: str = ""

    def __post_init__(self) -> None:
        _set_sample_arrays(self, "TrajectoryResult", read_only=False)

    @property
    def verified(self) -> bool:
        return self.verification is not None and self.verification.verified

    def resample(self, dt_s: float) -> TrajectoryResult:
        """The same trajectory on a uniform time grid of step ``dt_s`` (linear interpolation;
        the last sample is kept exactly)."""
        if not dt_s > 0:
            raise InputError(f"resample: dt_s must be > 0, got {dt_s!r}")
        t0, t1 = float(self.t_s[0]), float(self.t_s[-1])
        grid = np.append(np.arange(t0, t1, dt_s), t1)
        # strictly increasing support for interpolation
        t, idx = np.unique(self.t_s, return_index=True)
        changes = {"t_s": grid}
        for name in ARRAY_FIELDS[1:]:
            src = getattr(self, name)[idx]
            if name == "phase":
                k = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
                changes[name] = src[k]
            else:
                changes[name] = np.interp(grid, t, src)
        return replace(self, **changes)

    def as_rows(self) -> list[dict[str, float]]:
        """One dict per sample (for CSV writers at the edge)."""
        return [{name: (int(getattr(self, name)[i]) if name == "phase" else float(getattr(self, name)[i]))
                 for name in ARRAY_FIELDS} for i in range(len(self.t_s))]
