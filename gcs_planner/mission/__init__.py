"""gcs_planner.mission — typed mission items, path → mission / fence / setpoints, plan files.

Pure core: no pymavlink, no sockets; the file writers/readers take a path (the edge).
"""

from gcs_planner.mission.convert import EndAction, FirmwareProfile, build_mission
from gcs_planner.mission.fence import (
    FenceCircle,
    FencePolygon,
    build_fence,
    cover_polygon,
    fence_plan,
    fence_shapes,
)
from gcs_planner.mission.geojson import path_geojson, waypoint_features
from gcs_planner.mission.items import (
    GLOBAL_FRAMES,
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    MissionType,
    VehicleKind,
)
from gcs_planner.mission.kml import kml_document, write_kml
from gcs_planner.mission.qgc_plan import (
    parse_plan_document,
    plan_document,
    read_qgc_plan,
    write_qgc_plan,
)
from gcs_planner.mission.setpoints import SetpointSchedule, build_setpoints, setpoints_from_arrays
from gcs_planner.mission.waypoint_select import (
    LegReport,
    WaypointSelection,
    check_legs,
    corner_allowance_m,
    leg_allowances_m,
    select_waypoints,
)
from gcs_planner.mission.waypoints_file import (
    home_item,
    parse_waypoints,
    read_waypoints,
    waypoints_text,
    write_waypoints,
)

__all__ = [
    "GLOBAL_FRAMES", "EndAction", "FenceCircle", "FencePolygon", "Firmware", "FirmwareProfile",
    "LegReport", "MavCmd", "MavFrame", "MissionItem", "MissionPlan", "MissionType",
    "SetpointSchedule", "VehicleKind", "WaypointSelection", "build_fence", "build_mission",
    "build_setpoints", "check_legs", "corner_allowance_m", "cover_polygon", "fence_plan",
    "fence_shapes", "home_item", "kml_document", "leg_allowances_m", "parse_plan_document",
    "parse_waypoints", "path_geojson", "plan_document", "read_qgc_plan", "read_waypoints",
    "select_waypoints", "setpoints_from_arrays", "waypoint_features", "waypoints_text",
    "write_kml", "write_qgc_plan", "write_waypoints",
]
