"""A documented expert on a real robot map (e.g. Nav2's warehouse): demonstrations for a map of
10^6 cells whose true cost is known, so that what a reward learned there gets right can be
measured.

Features, from the map alone (:func:`map_feature_stack`):

* ``passable`` (1/0);
* ``obstacle_distance``: metres from the cell to the nearest obstacle, clipped at ``clip_m``;
* ``free_width``: the width of the free space around the cell, 2 x the largest obstacle
  distance within ``width_radius_m`` (an aisle's width at every cell across it), clipped at
  2 x ``width_radius_m``.

The expert (:func:`expert_cost`) keeps its distance from obstacles and prefers wide aisles:

    cost = 1 + wall_cost * exp(-obstacle_distance / wall_scale_m) + narrow_cost * (1 - free_width / (2 width_radius_m))

per cell entered, and drives the least-cost 8-connected path (no corner cutting) between a start
and a goal ``min_m`` .. ``max_m`` metres apart (straight-line). :func:`map_expert_dataset` builds a
:class:`~deep_irl.data.GridDataset` of the same map three times (train, validation, test), each
with its own paths and no goal (the likelihood objective needs none), the true reward -cost in
``true_reward``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import maximum_filter

from deep_irl.data.grid import GridDataset
from deep_irl.io.map_features import obstacle_distance
from deep_irl.io.ros_map import RosMap
from deep_irl.planning.search import least_cost_path

FEATURE_NAMES = ["passable", "obstacle_distance", "free_width"]
FEATURE_UNITS = ["1", "m", "m"]


@dataclass(frozen=True)
class MapExpert:
    """The expert's settings (module docstring)."""

    clip_m: float = 1.5
    width_radius_m: float = 1.0
    wall_cost: float = 4.0
    wall_scale_m: float = 0.25
    narrow_cost: float = 2.0


def map_feature_stack(ros_map: RosMap, expert: MapExpert = MapExpert()) -> tuple[np.ndarray, np.ndarray]:
    """(features (3, H, W) float32 in :data:`FEATURE_NAMES` order, passable (H, W))."""
    passable = ros_map.passable()
    res = ros_map.resolution
    dist = obstacle_distance(passable, res)  # unclipped: the width needs the full distance
    k = 2 * int(round(expert.width_radius_m / res)) + 1
    width = np.minimum(2.0 * maximum_filter(dist, size=k), 2.0 * expert.width_radius_m) * passable
    feats = np.stack([passable.astype(np.float32), np.minimum(dist, expert.clip_m), width]).astype(np.float32)
    return feats, passable


def expert_cost(features: np.ndarray, expert: MapExpert = MapExpert()) -> np.ndarray:
    """The expert's cost (H, W) per cell entered, from features in :data:`FEATURE_NAMES` order."""
    _, dist, width = features.astype(np.float64)
    wall = expert.wall_cost * np.exp(-dist / expert.wall_scale_m)
    narrow = expert.narrow_cost * (1.0 - width / (2.0 * expert.width_radius_m))
    return 1.0 + wall + narrow


def sample_paths(
    passable: np.ndarray,
    cost: np.ndarray,
    n: int,
    resolution: float,
    rng: np.random.Generator,
    min_m: float = 3.0,
    max_m: float = 10.0,
    min_clearance_m: float = 0.3,
    max_states: int | None = None,
) -> list[np.ndarray]:
    """``n`` expert paths (L, 2) between random start / goal cells with at least
    ``min_clearance_m`` to obstacles, ``min_m`` .. ``max_m`` apart (straight line), of at most
    ``max_states`` cells (a path that detours further is drawn again)."""
    dist = obstacle_distance(passable, resolution)
    cells = np.argwhere(passable & (dist >= min_clearance_m))
    paths = []
    while len(paths) < n:
        a = cells[rng.integers(len(cells))]
        d = np.hypot(*(cells - a).T) * resolution
        near = cells[(d >= min_m) & (d <= max_m)]
        if not len(near):
            continue
        b = near[rng.integers(len(near))]
        path = least_cost_path(passable, cost, tuple(a), tuple(b))
        if path is not None and (max_states is None or len(path) <= max_states):
            paths.append(path.astype(np.int64))
    return paths


def map_expert_dataset(
    ros_map: RosMap,
    paths_per_split: tuple[int, int, int] = (20, 20, 20),
    seed: int = 0,
    expert: MapExpert = MapExpert(),
    min_m: float = 3.0,
    max_m: float = 10.0,
    max_states: int | None = None,
) -> GridDataset:
    """The map three times (train / validation / test with ``data.split=[0.34, 0.33, 0.33]``),
    each with its own expert paths, no goals, and the true reward -cost (module docstring)."""
    feats, passable = map_feature_stack(ros_map, expert)
    cost = expert_cost(feats, expert)
    rng = np.random.default_rng(seed)
    trajs, traj_map = [], []
    for m, n in enumerate(paths_per_split):
        for p in sample_paths(
            passable, cost, n, ros_map.resolution, rng, min_m, max_m, max_states=max_states
        ):
            trajs.append(p)
            traj_map.append(m)
    n_maps = len(paths_per_split)
    reward = np.where(passable, -cost, 0.0).astype(np.float32)
    meta = {
        "generator": "map_expert",
        "map_yaml": ros_map.yaml_path,
        "seed": int(seed),
        "expert": asdict(expert),
        "paths_per_split": list(paths_per_split),
        "path_length_m": [min_m, max_m],
        "max_states": max_states,
        "gamma": 1.0,
    }
    return GridDataset(
        features=[feats] * n_maps,
        passable=[passable] * n_maps,
        feature_names=list(FEATURE_NAMES),
        trajectories=trajs,
        traj_map=np.asarray(traj_map),
        true_reward=[reward] * n_maps,
        cell_size=np.full(n_maps, ros_map.resolution),
        origin=np.tile(ros_map.origin_xy, (n_maps, 1)),
        feature_units=list(FEATURE_UNITS),
        meta=meta,
        source=f"{ros_map.yaml_path} (expert paths)",
    )
