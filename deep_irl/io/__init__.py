"""Input formats: ROS map_server maps and recorded paths (:mod:`deep_irl.io.ros_map`)."""

from deep_irl.io.ros_map import (
    RecordedPath,
    RosMap,
    RosMapError,
    cell_to_world,
    densify_cells,
    load_ros_map,
    map_features,
    path_to_cells,
    read_path_csv,
    ros_map_dataset,
    world_to_cell,
)

__all__ = [
    "RecordedPath",
    "RosMap",
    "RosMapError",
    "cell_to_world",
    "densify_cells",
    "load_ros_map",
    "map_features",
    "path_to_cells",
    "read_path_csv",
    "ros_map_dataset",
    "world_to_cell",
]
