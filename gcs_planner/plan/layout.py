"""The plan directory's layout: which file holds what (the only module that names them).

A plan directory (``gcs-planner plan --out DIR``, a daemon plan folder, the demo's scenario
folders) holds:

========================  ===================================================================
``plan.json``             the bundle's summary (schema in :mod:`gcs_planner.plan.schema`)
``trajectory.csv``        the flown trajectory's samples (columns in :mod:`gcs_planner.plan.files`)
``path.geojson``          seed, optimal, corridor, obstacles, waypoints (lon/lat)
``mission.plan``          the mission and fence, QGroundControl JSON
``mission.waypoints``     the mission, QGC WPL 110 text
``mission.kml``           the mission and paths for Google Earth
``plan.png``              the route over the map (figure)
``states.png``            states and controls over time (figure)
========================  ===================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

PLAN_JSON = "plan.json"
TRAJECTORY_CSV = "trajectory.csv"
PATH_GEOJSON = "path.geojson"
MISSION_PLAN = "mission.plan"
MISSION_WAYPOINTS = "mission.waypoints"
MISSION_KML = "mission.kml"
PLAN_PNG = "plan.png"
STATES_PNG = "states.png"

#: Every file a complete plan directory holds, in the order they are written.
ALL_FILES = (TRAJECTORY_CSV, PATH_GEOJSON, MISSION_PLAN, MISSION_WAYPOINTS, MISSION_KML,
             PLAN_PNG, STATES_PNG, PLAN_JSON)


@dataclass(frozen=True)
class PlanLayout:
    """The paths of one plan directory's files."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def plan_json(self) -> Path:
        return self.root / PLAN_JSON

    @property
    def trajectory_csv(self) -> Path:
        return self.root / TRAJECTORY_CSV

    @property
    def path_geojson(self) -> Path:
        return self.root / PATH_GEOJSON

    @property
    def mission_plan(self) -> Path:
        return self.root / MISSION_PLAN

    @property
    def mission_waypoints(self) -> Path:
        return self.root / MISSION_WAYPOINTS

    @property
    def mission_kml(self) -> Path:
        return self.root / MISSION_KML

    @property
    def plan_png(self) -> Path:
        return self.root / PLAN_PNG

    @property
    def states_png(self) -> Path:
        return self.root / STATES_PNG

    def is_plan_dir(self) -> bool:
        """True if the directory holds a ``plan.json``."""
        return self.plan_json.is_file()

    def mission_file(self) -> Path | None:
        """The mission file to upload: ``mission.plan``, else ``mission.waypoints``, else None."""
        for p in (self.mission_plan, self.mission_waypoints):
            if p.is_file():
                return p
        return None


def plan_dir_of(path: str | Path) -> Path | None:
    """The plan directory ``path`` is (a directory) or lies in (a mission file next to a
    ``plan.json``); None when it is neither."""
    p = Path(path)
    if p.is_dir():
        return p
    if p.is_file() and PlanLayout(p.parent).is_plan_dir():
        return p.parent
    return None
