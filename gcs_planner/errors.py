"""Errors raised by gcs-planner.

Everything the package raises derives from :class:`PlannerError` (and, where it fits, from the
matching built-in exception so that generic handlers still work).  Each carries the context a
user needs to act: the file and feature index, the solver status, the mission item index, the
endpoint.  The CLI maps each class to an exit code (``exit_code``), as the README's Command line section lists::

    PlannerError                          exit 1 (unexpected)
    ├── ConfigError(ValueError)           exit 2  usage or configuration error
    ├── InputError(ValueError)            exit 3  bad map or plan input
    │   ├── GeodataError                          a bad city map (file, feature index, field)
    │   ├── PlanFileError                         a bad .plan / .waypoints / plan directory
    │   └── LandingBlocked                        a NAV_LAND end near a building (any height)
    ├── NoPathError                       exit 4  no channel wide enough / start or goal blocked
    │   └── BudgetExceeded                        a stage's work budget (corners, expansions)
    │       └── StageBudgetExceeded               a plan stage's time budget (service.stages)
    ├── TrajectoryInfeasible              exit 5  solver failure or infeasibility (solver status)
    │   └── VerificationFailed                    solved, but independent verification failed
    ├── LinkError(ConnectionError)        exit 6  link or upload failure
    │   └── UploadRejected                        the vehicle NACKed (result code, item index)
    ├── PreflightFailed                   exit 7  a pre-flight check refused the flight
    └── FlightAborted                     exit 8  the flight watch took its safety action
"""

from __future__ import annotations


class PlannerError(Exception):
    """Root of every error gcs-planner raises."""

    exit_code: int = 1


#: Longest reason an input error carries: it names what and where, it never echoes a whole
#: (possibly huge) input back.
MAX_REASON_CHARS = 400


def bounded(text: str, limit: int = MAX_REASON_CHARS) -> str:
    """``text`` cut to ``limit`` characters (with "..." when cut)."""
    text = str(text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class ConfigError(PlannerError, ValueError):
    """A usage or configuration error: a bad flag value, unit or option."""

    exit_code = 2


class InputError(PlannerError, ValueError):
    """Bad input data (map, plan file, request body)."""

    exit_code = 3


class GeodataError(InputError):
    """A city map that cannot be read; the message names the file, feature index and field.

    Parameters
    ----------
    message : str
        What was wrong.
    path : str, optional
        The map file.
    feature_index : int, optional
        Index of the offending feature in ``features``.
    field : str, optional
        The property or member at fault (``"geometry.coordinates"``, ``"properties.height"``).
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        feature_index: int | None = None,
        field: str | None = None,
    ) -> None:
        message = bounded(message)
        self.path = path
        self.feature_index = feature_index
        self.field = field
        self.reason = message
        where = []
        if path is not None:
            where.append(str(path))
        if feature_index is not None:
            where.append(f"feature {feature_index}")
        if field is not None:
            where.append(f"field {field!r}")
        super().__init__(f"{': '.join(where)}: {message}" if where else message)


class PlanFileError(InputError):
    """A plan file (.plan, .waypoints, plan.json) that cannot be read; names file and item."""

    def __init__(self, message: str, *, path: str | None = None, item: int | None = None) -> None:
        message = bounded(message)
        self.path = path
        self.item = item
        where = []
        if path is not None:
            where.append(str(path))
        if item is not None:
            where.append(f"item {item}")
        super().__init__(f"{': '.join(where)}: {message}" if where else message)


class LandingBlocked(InputError):
    """``--end-action land`` whose descent (copter: at the goal; plane: the straight-in
    approach, touchdown and rollout) comes within the clearance of a building footprint of any
    height (:mod:`gcs_planner.mission.landing`); exit 3 like the other endpoint errors (a goal
    in or near a tower).  Names the building and the distance; never gives a mission."""

    def __init__(self, message: str, *, building: str = "", distance_m: float = 0.0) -> None:
        self.building = building
        self.distance_m = distance_m
        super().__init__(bounded(message, 2 * MAX_REASON_CHARS))


class NoPathError(PlannerError):
    """No path exists with the requested clearance (or start/goal are blocked)."""

    exit_code = 4

    def __init__(self, message: str, *, radius_m: float | None = None) -> None:
        self.radius_m = radius_m
        super().__init__(message)


class BudgetExceeded(NoPathError):
    """A planning stage would exceed its work budget (the message names the stage, its size and
    the budget); no path was found within it."""

    def __init__(self, message: str, *, stage: str = "", size: int = 0, budget: int = 0) -> None:
        self.stage = stage
        self.size = size
        self.budget = budget
        super().__init__(message)


class StageBudgetExceeded(BudgetExceeded):
    """A stage of ``plan`` ran past its time budget (the message names the stage, the time it
    ran, its budget and how to raise it); nothing was planned."""

    def __init__(self, message: str, *, stage: str = "", ran_s: float = 0.0,
                 budget_s: float = 0.0) -> None:
        self.ran_s = ran_s
        self.budget_s = budget_s
        super().__init__(message, stage=stage)


class TrajectoryInfeasible(PlannerError):
    """The optimal-control solve failed or is infeasible; carries the solver status."""

    exit_code = 5

    def __init__(self, message: str, *, solver_status: str | None = None) -> None:
        self.solver_status = solver_status
        super().__init__(message if solver_status is None else f"{message} (solver: {solver_status})")


class VerificationFailed(TrajectoryInfeasible):
    """A trajectory that failed independent verification (never uploaded)."""


class LinkError(PlannerError, ConnectionError):
    """A MAVLink link or protocol failure (timeout, lost link); carries the endpoint."""

    exit_code = 6

    def __init__(self, message: str, *, endpoint: str | None = None) -> None:
        self.endpoint = endpoint
        super().__init__(message if endpoint is None else f"{endpoint}: {message}")


class UploadRejected(LinkError):
    """The vehicle rejected an upload: MAV_MISSION_RESULT code and the item index."""

    def __init__(
        self,
        message: str,
        *,
        result_code: int | None = None,
        result_name: str | None = None,
        item_index: int | None = None,
        endpoint: str | None = None,
    ) -> None:
        self.result_code = result_code
        self.result_name = result_name
        self.item_index = item_index
        parts = [message]
        if result_name is not None:
            parts.append(f"[{result_name}]")
        if item_index is not None:
            parts.append(f"at item {item_index}")
        super().__init__(" ".join(parts), endpoint=endpoint)


class PreflightFailed(PlannerError):
    """Pre-flight checks failed (``--force`` overrides); one line per failed check."""

    exit_code = 7

    def __init__(self, failures: list[str] | tuple[str, ...]) -> None:
        self.failures = tuple(failures)
        lines = "\n".join(f"  - {f}" for f in self.failures)
        super().__init__(f"pre-flight checks failed ({len(self.failures)}); not flying "
                         f"(--force overrides):\n{lines}")


class FlightAborted(PlannerError):
    """The flight watch saw a breach (clearance, fence, link) and commanded its safety action."""

    exit_code = 8

    def __init__(self, message: str, *, action: str | None = None,
                 events: tuple = ()) -> None:
        self.action = action
        self.events = tuple(events)
        super().__init__(message)
