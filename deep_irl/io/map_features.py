"""Per-cell features of a ROS map: passable, distance to obstacles (metres), occupancy, and extra
raster layers (images or ``.npy``) of the map's size. What :mod:`deep_irl.io.recorded_paths`
builds datasets from and ``deep-irl-costmap`` extracts from a user's map with the settings a model
was trained with.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping

import numpy as np
from scipy.ndimage import distance_transform_edt

from deep_irl.io.ros_map import OCCUPIED, QUANTUM_MAX, UNKNOWN, RosMap, RosMapError, read_image_quanta


def obstacle_distance(passable: np.ndarray, resolution: float, clip: float | None = None) -> np.ndarray:
    """Euclidean distance in metres from each cell centre to the nearest impassable cell centre
    (0 on impassable cells; the map border is not an obstacle). Clipped at ``clip`` when given;
    without any impassable cell every cell gets ``clip`` (or the map diagonal)."""
    passable = np.asarray(passable, dtype=bool)
    if passable.all():
        far = clip if clip is not None else math.hypot(*passable.shape) * resolution
        return np.full(passable.shape, far, dtype=np.float32)
    d = distance_transform_edt(passable) * resolution
    if clip is not None:
        d = np.minimum(d, clip)
    return d.astype(np.float32)


def read_layer(path: str | os.PathLike, shape: tuple[int, int], name: str, owner: str) -> np.ndarray:
    """An extra raster layer: an image (grey value = mean of R, G, B in [0, 1], alpha ignored; row 0
    = top, like the map) or a float ``.npy`` (H, W) used as is. Must have the map's size."""
    path = os.fspath(path)
    if path.endswith(".npy"):
        if not os.path.isfile(path):
            raise RosMapError(f"{path}: layer {name!r} does not exist. Fix the file name.")
        try:
            arr = np.load(path, allow_pickle=False)
        except Exception as e:
            raise RosMapError(f"{path}: layer {name!r} is not a readable .npy ({e}). Re-create it.") from e
        if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.number):
            raise RosMapError(
                f"{path}: layer {name!r} has shape {arr.shape} / dtype {arr.dtype}; "
                "a layer must be a numeric (H, W) array. Fix it."
            )
        value = arr.astype(np.float64)
    else:
        rgb, _ = read_image_quanta(path, what=f"layer {name!r}", owner=owner)
        value = rgb.sum(2) / (3.0 * QUANTUM_MAX)
    if value.shape != tuple(shape):
        raise RosMapError(
            f"{path}: layer {name!r} is {value.shape[0]} x {value.shape[1]} (rows x cols) but the map "
            f"{owner} is {shape[0]} x {shape[1]}. Resample the layer to the map's size."
        )
    if not np.all(np.isfinite(value)):
        raise RosMapError(f"{path}: layer {name!r} holds NaN/inf values. Replace them with finite numbers.")
    return value.astype(np.float32)


def map_features(
    ros_map: RosMap,
    unknown_passable: bool = False,
    lethal_threshold: int = OCCUPIED,
    distance_clip: float | None = None,
    extra_layers: Mapping[str, str | os.PathLike] | None = None,
    occupancy_channel: bool = False,
) -> tuple[np.ndarray, np.ndarray, list[str], list[str]]:
    """Features of a map: ``(features (C, H, W) float32, passable (H, W) bool, names, units)``.

    Channels: ``passable`` (1/0), ``obstacle_distance`` (metres to the nearest impassable cell,
    clipped at ``distance_clip``), ``occupancy`` (value / 100, unknown = 1; only with
    ``occupancy_channel``), then one channel per ``extra_layers`` entry (name -> image or .npy).
    """
    passable = ros_map.passable(unknown_passable, lethal_threshold)
    chans = [passable.astype(np.float32), obstacle_distance(passable, ros_map.resolution, distance_clip)]
    names = ["passable", "obstacle_distance"]
    units = ["1", "m"]
    if occupancy_channel:
        occ = ros_map.occupancy.astype(np.float32) / 100.0
        occ[ros_map.occupancy == UNKNOWN] = 1.0
        chans.append(occ)
        names.append("occupancy")
        units.append("1")
    for name, path in (extra_layers or {}).items():
        if name in names:
            raise RosMapError(
                f"{path}: layer name {name!r} is already used by {names}. Give the layer another name."
            )
        chans.append(read_layer(path, ros_map.shape, name, ros_map.yaml_path))
        names.append(str(name))
        units.append("1" if not os.fspath(path).endswith(".npy") else "?")
    return np.stack(chans, 0), passable, names, units
