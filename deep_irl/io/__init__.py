"""Input formats: ROS map_server maps (:mod:`deep_irl.io.ros_map`), their per-cell features
(:mod:`deep_irl.io.map_features`), recorded CSV paths snapped to cells and the dataset built from
both (:mod:`deep_irl.io.recorded_paths`); robot poses from ROS 1 / ROS 2 bags snapped to
pose-lattice paths (:mod:`deep_irl.io.bags`)."""

from deep_irl.io.bags import BagError, RecordedPoses, SnappedPath, read_bag_poses, snap_to_lattice
from deep_irl.io.map_features import map_features
from deep_irl.io.recorded_paths import (
    RecordedPath,
    densify_cells,
    path_to_cells,
    read_path_csv,
    ros_map_dataset,
)
from deep_irl.io.ros_map import RosMap, RosMapError, cell_to_world, load_ros_map, world_to_cell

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
