"""Input formats: ROS map_server maps and recorded paths (:mod:`deep_irl.io.ros_map`); robot poses
from ROS 1 / ROS 2 bags snapped to lattice paths (:mod:`deep_irl.io.bags`)."""

from deep_irl.io.bags import BagError, RecordedPoses, SnappedPath, read_bag_poses, snap_to_lattice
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
    "BagError",
    "RecordedPoses",
    "SnappedPath",
    "read_bag_poses",
    "snap_to_lattice",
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
