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
:class:`~deep_irl.data.GridDataset` with the true reward -cost in ``true_reward``: the whole map
three times (train, validation, test), each with its own paths and no goal; or, with ``margin``,
one window per path (:mod:`deep_irl.data.windows`) whose goal is the path's last cell, the
windows of each part in one ``map_group`` (so ``data.split`` keeps the parts apart).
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
    margin: int | None = None,
) -> GridDataset:
    """Expert paths on the map in three parts (train / validation / test with
    ``data.split=[0.34, 0.33, 0.33]``; module docstring): the whole map per part without goals, or
    with ``margin`` a window per path with its goal."""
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
    if margin is not None:
        meta["windows_margin"] = int(margin)
        return _windows(feats, passable, reward, trajs, traj_map, ros_map, int(margin), meta)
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


def _windows(feats, passable, reward, trajs, part, ros_map: RosMap, margin: int, meta: dict) -> GridDataset:
    """One window per path, its goal the path's last cell, map_group = its part."""
    from deep_irl.data.windows import demonstration_windows

    goals = []
    for p in trajs:
        g = np.zeros_like(passable)
        g[p[-1, 0], p[-1, 1]] = True
        goals.append(g)
    n = len(trajs)
    whole = GridDataset(  # one entry per path sharing the arrays (never saved whole)
        features=[feats] * n,
        passable=[passable] * n,
        feature_names=list(FEATURE_NAMES),
        trajectories=trajs,
        traj_map=np.arange(n),
        goals=goals,
        true_reward=[reward] * n,
        cell_size=np.full(n, ros_map.resolution),
        origin=np.tile(ros_map.origin_xy, (n, 1)),
        feature_units=list(FEATURE_UNITS),
        map_group=np.asarray(part),
        meta=meta,
        source=f"{ros_map.yaml_path} (expert paths)",
    )
    return demonstration_windows(whole, margin)
