"""City maps: GeoJSON footprints → validated buildings → heights → obstacles in local ENU metres.

Public API::

    load_map(path) -> CityMap
    build_obstacles(city, *, frame, area_m, alt_cap_m, vertical_margin_m, level_height_m=4.0,
                    unknown_height=UnknownHeight.OBSTACLE, min_area_m2=1.0) -> ObstacleMap
    chicago_paper_obstacles(repo_geodata_dir=None) -> ObstacleMap
    gcs_planner.maps.synthetic.synthetic_city(seed, *, n_segments, ...) -> ObstacleMap
"""

from gcs_planner.maps.citymap import Building, CityMap, load_map, parse_feature_collection
from gcs_planner.maps.heights import HeightInfo, HeightSource, read_height
from gcs_planner.maps.obstacles import (
    ObstacleMap,
    ObstacleSummary,
    UnknownHeight,
    build_obstacles,
    chicago_paper_obstacles,
    default_geodata_dir,
    paper_area_m,
    to_enu,
)

__all__ = [
    "Building", "CityMap", "HeightInfo", "HeightSource", "ObstacleMap", "ObstacleSummary",
    "UnknownHeight", "build_obstacles", "chicago_paper_obstacles", "default_geodata_dir",
    "load_map", "paper_area_m", "parse_feature_collection", "read_height", "to_enu",
]
