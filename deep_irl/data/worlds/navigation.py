"""Procedural outdoor navigation maps with a hidden non-linear traversal cost and least-cost experts.

Terrain (one class per cell, drawn in this order, later layers overwrite earlier ones):

1. grass everywhere;
2. water: blobs, the cells where Gaussian-smoothed white noise (sigma ``2.5`` cells) exceeds its
   ``1 - f`` quantile, f ~ U(0, ``max_water_fraction``) per map;
3. paths: 1-3 footpaths, polylines of 3 vertices, the first on a road cell when the map has
   one (drawn after the roads are known), half-width 0.75 cells; paths overwrite water
   (footbridges);
4. roads: 1-2 polylines from one map border to another through a random interior waypoint,
   width U(2.5, 3.5) cells; roads overwrite everything (bridges);
5. buildings: up to U{2..6} axis-aligned rectangles (sides 3-8 cells) placed on grass only (no
   road, path or water cell under them), at least one cell apart from each other;
6. passable cells cut off from the largest 4-connected passable region (pockets enclosed by
   buildings and the map edge) become buildings, so every passable cell is reachable.

Buildings are impassable; everything else is passable. Features (6 channels, ``FEATURE_NAMES``):
one-hot ``road``, ``path``, ``grass``, ``water`` (all 0 on buildings), ``dist_building`` and
``dist_water``: the Euclidean distance in metres from the cell centre to the nearest building /
water cell centre (0 on such a cell), clipped at ``clip_m`` (10 m; also the value when the map
has no building / water).

Hidden cost of a passable cell (a non-linear function of the features, positive everywhere)::

    cost = base[terrain] + building_weight * exp(-dist_building / building_sigma)
                         + water_weight * exp(-dist_water / water_sigma)

with base road 1.0, path 1.3, grass 2.5, water 25.0 (see :class:`NavigationCost`). The true
reward is ``-cost`` on passable cells and 0 on buildings (never a state).

Each dataset map is one (terrain, goal) pair: the goal is the map's single goal (terminal) cell,
and 1-4 expert paths from distinct starts lead to it, each the least-cost 8-connected path of
:func:`deep_irl.planning.least_cost_path` (path cost = sum of the visited cells' costs, start and
goal included), which maximises the undiscounted return under ``true_reward`` in the planner's
semantics. Goals and starts lie on non-water cells, starts at least ``min_separation_m`` from
the goal (Euclidean). MDP: ``connectivity=8, invalid="mask", slip=0``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt, gaussian_filter, label

from deep_irl.data.grid import GridDataset
from deep_irl.mdp import MOVES_8
from deep_irl.planning import least_cost_path

ROAD, PATH, GRASS, WATER, BUILDING = range(5)
TERRAIN_NAMES = ("road", "path", "grass", "water", "building")
FEATURE_NAMES = ["road", "path", "grass", "water", "dist_building", "dist_water"]
FEATURE_UNITS = ["1", "1", "1", "1", "m", "m"]
CONNECTIVITY = 8


@dataclass(frozen=True)
class NavigationCost:
    """Parameters of the hidden traversal cost (cost units per visited cell; distances in metres)."""

    road: float = 1.0
    path: float = 1.3
    grass: float = 2.5
    water: float = 25.0
    building_weight: float = 4.0
    building_sigma: float = 0.75
    water_weight: float = 1.0
    water_sigma: float = 0.5


# ---------------------------------------------------------------------- terrain generation
def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (P, S) from points (P, 2) to the segments a[s] -> b[s] (S, 2 each)."""
    ab = b - a  # (S, 2)
    ap = points[:, None, :] - a[None]  # (P, S, 2)
    denom = np.maximum((ab * ab).sum(-1), 1e-12)
    t = np.clip((ap * ab[None]).sum(-1) / denom, 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * ab[None], axis=-1)


def polyline_mask(shape: tuple[int, int], vertices: np.ndarray, half_width: float) -> np.ndarray:
    """bool (H, W): cells whose centre lies within ``half_width`` cells of the polyline (V, 2) (row, col)."""
    H, W = shape
    rr, cc = np.mgrid[0:H, 0:W]
    pts = np.stack([rr.ravel(), cc.ravel()], 1).astype(np.float64)
    v = np.asarray(vertices, dtype=np.float64)
    d = segment_distance(pts, v[:-1], v[1:]).min(1)
    return (d <= half_width).reshape(H, W)


def _border_point(side: int, size: int, rng: np.random.Generator) -> np.ndarray:
    u = rng.uniform(0, size - 1)
    return np.array([(0.0, u), (u, size - 1.0), (size - 1.0, u), (u, 0.0)][side])


def generate_terrain(
    size: int,
    rng: np.random.Generator,
    *,
    max_water_fraction: float = 0.12,
    max_buildings: int = 6,
) -> np.ndarray:
    """A random terrain map int8 (size, size) of class indices (ROAD, PATH, GRASS, WATER, BUILDING);
    the layers of the module docstring."""
    shape = (size, size)
    terrain = np.full(shape, GRASS, dtype=np.int8)
    # water blobs
    frac = rng.uniform(0.0, max_water_fraction)
    noise = gaussian_filter(rng.standard_normal(shape), sigma=2.5, mode="reflect")
    if frac > 0.01:
        terrain[noise > np.quantile(noise, 1.0 - frac)] = WATER
    # roads (computed first, drawn after the paths so that they win)
    road = np.zeros(shape, dtype=bool)
    for _ in range(int(rng.integers(1, 3))):
        s0, s1 = rng.choice(4, size=2, replace=False)
        mid = rng.uniform(0.25, 0.75, size=2) * (size - 1)
        verts = np.stack([_border_point(s0, size, rng), mid, _border_point(s1, size, rng)])
        road |= polyline_mask(shape, verts, rng.uniform(2.5, 3.5) / 2)
    # footpaths, branching off a road
    road_cells = np.argwhere(road)
    for _ in range(int(rng.integers(1, 4))):
        verts = rng.uniform(0, size - 1, size=(3, 2))
        if len(road_cells):
            verts[0] = road_cells[rng.integers(len(road_cells))]
        terrain[polyline_mask(shape, verts, 0.75)] = PATH
    terrain[road] = ROAD
    # buildings on grass, one cell apart
    building = np.zeros(shape, dtype=bool)
    target, placed = int(rng.integers(2, max_buildings + 1)), 0
    for _ in range(10 * max_buildings):
        if placed == target:
            break
        h, w = rng.integers(3, 9, size=2)
        r, c = rng.integers(0, size - h + 1), rng.integers(0, size - w + 1)
        if np.any(terrain[r : r + h, c : c + w] != GRASS):
            continue
        if np.any(building[max(r - 1, 0) : r + h + 1, max(c - 1, 0) : c + w + 1]):
            continue
        building[r : r + h, c : c + w] = True
        placed += 1
    terrain[building] = BUILDING
    # pockets cut off by buildings become buildings
    labels, n = label(terrain != BUILDING)  # 4-connected: 8-moves without corner cutting connect the same
    if n > 1:
        sizes = np.bincount(labels.ravel())[1:]
        terrain[(labels > 0) & (labels != 1 + int(np.argmax(sizes)))] = BUILDING
    return terrain


# ---------------------------------------------------------------------- features and cost
def navigation_features(terrain: np.ndarray, cell_size: float = 0.5, clip_m: float = 10.0) -> np.ndarray:
    """Features (6, H, W) float32 of a terrain class map (H, W): one-hot road/path/grass/water, then
    the distances in metres to the nearest building and water cell, clipped at ``clip_m``."""
    terrain = np.asarray(terrain)
    onehot = np.stack([terrain == k for k in (ROAD, PATH, GRASS, WATER)]).astype(np.float32)
    dists = []
    for k in (BUILDING, WATER):
        mask = terrain == k
        if mask.any():
            d = distance_transform_edt(~mask, sampling=cell_size)
            dists.append(np.minimum(d, clip_m))
        else:
            dists.append(np.full(terrain.shape, clip_m))
    return np.concatenate([onehot, np.stack(dists).astype(np.float32)])


def navigation_cost(features: np.ndarray, cost: NavigationCost = NavigationCost()) -> np.ndarray:
    """The hidden cost (..., H, W) from features (..., 6, H, W) (the formula of the module docstring;
    on buildings it is meaningless, see :func:`navigation_reward`)."""
    f = np.asarray(features, dtype=np.float64)
    base = np.array([cost.road, cost.path, cost.grass, cost.water])
    out = np.tensordot(base, f[..., :4, :, :], axes=([0], [-3]))
    out = out + cost.building_weight * np.exp(-f[..., 4, :, :] / cost.building_sigma)
    return out + cost.water_weight * np.exp(-f[..., 5, :, :] / cost.water_sigma)


def navigation_reward(features: np.ndarray, passable: np.ndarray, cost: NavigationCost = NavigationCost()):
    """True reward float32 (..., H, W): ``-cost`` on passable cells, 0 on buildings."""
    return np.where(passable, -navigation_cost(features, cost), 0.0).astype(np.float32)


# ---------------------------------------------------------------------- tasks and experts
_MOVE_INDEX = np.full((3, 3), -1, dtype=np.int64)
for _a, (_dr, _dc) in enumerate(MOVES_8):
    _MOVE_INDEX[_dr + 1, _dc + 1] = _a


def path_actions(path: np.ndarray) -> np.ndarray:
    """The MOVES_8 action index of each step of a (L, 2) path: (L - 1,)."""
    d = np.diff(np.asarray(path, dtype=np.int64), axis=0)
    return _MOVE_INDEX[d[:, 0] + 1, d[:, 1] + 1]


def sample_tasks(
    terrain: np.ndarray,
    n_goals: int,
    paths_per_goal: tuple[int, int],
    min_separation: float,
    rng: np.random.Generator,
    max_separation: float | None = None,
) -> list[tuple[tuple[int, int], np.ndarray]]:
    """``n_goals`` distinct goals, each with U{paths_per_goal} distinct starts at least
    ``min_separation`` (and at most ``max_separation``, when given) cells away: a list of
    (goal (row, col), starts (k, 2)). Goals and starts lie on passable non-water cells (all of
    them reachable, see :func:`generate_terrain`)."""
    ok = (terrain != BUILDING) & (terrain != WATER)
    cells = np.argwhere(ok)
    lo, hi = paths_per_goal
    tasks = []
    for g in rng.permutation(len(cells)):
        if len(tasks) == n_goals:
            break
        goal = cells[g]
        dist = np.hypot(*(cells - goal).T)
        far = cells[
            (dist >= min_separation) & (dist <= (np.inf if max_separation is None else max_separation))
        ]
        k = int(rng.integers(lo, hi + 1))
        if len(far) < k:
            continue
        tasks.append(((int(goal[0]), int(goal[1])), far[rng.choice(len(far), size=k, replace=False)]))
    if len(tasks) < n_goals:
        raise RuntimeError(f"sample_tasks: only {len(tasks)} of {n_goals} goals have far enough starts")
    return tasks


def expert_path(passable: np.ndarray, cost: np.ndarray, start: Sequence[int], goal: Sequence[int]):
    """The expert: the least-cost 8-connected path start -> goal (L, 2) (``least_cost_path``)."""
    path = least_cost_path(passable, cost, start, goal, connectivity=CONNECTIVITY)
    if path is None:
        raise RuntimeError(f"expert_path: goal {tuple(goal)} unreachable from {tuple(start)}")
    return path


#: the generator arguments a terrain dataset records (``meta.parameters``)
TERRAIN_PARAMETERS = (
    "n_terrains", "size", "goals_per_terrain", "paths_per_goal", "cell_size", "min_separation_m", "clip_m",
)  # fmt: skip


def terrain_meta(generator: str, seed: int, objective: str, cost: NavigationCost, **parameters) -> dict:
    """The provenance of a dataset made on generated terrains (navigation and car worlds)."""
    params = {k: list(v) if isinstance(v, tuple) else v for k, v in parameters.items()}
    return {
        "generator": generator,
        "seed": int(seed),
        "gamma": 1.0,
        "objective": objective,
        "parameters": params,
        "cost": asdict(cost),
    }


def terrain_fields(features, passable, traj_map, terrain_of_map, cell_size: float, meta: dict) -> dict:
    """The dataset arguments the terrain worlds share (navigation grid, car pose lattice)."""
    n = len(features)
    return {
        "features": features,
        "passable": passable,
        "feature_names": list(FEATURE_NAMES),
        "traj_map": np.asarray(traj_map, dtype=np.int64),
        "cell_size": np.full(n, cell_size),
        "feature_units": list(FEATURE_UNITS),
        "map_group": np.asarray(terrain_of_map, dtype=np.int64),
        "meta": meta,
    }


def make_navigation(
    n_terrains: int = 25,
    size: int = 32,
    goals_per_terrain: int = 4,
    paths_per_goal: tuple[int, int] = (1, 4),
    seed: int = 0,
    *,
    cell_size: float = 0.5,
    min_separation_m: float = 6.0,
    clip_m: float = 10.0,
    cost: NavigationCost = NavigationCost(),
    max_separation_m: float | None = None,
) -> GridDataset:
    """``n_terrains * goals_per_terrain`` (terrain, goal) maps with least-cost expert paths
    (starts at least ``min_separation_m`` and, when given, at most ``max_separation_m`` from the
    goal: local demonstrations on large maps).

    ``map_group`` holds each map's terrain index: maps sharing a terrain differ only in their goal,
    so ``GridDataset.split`` keeps a terrain on one side.
    """
    rng = np.random.default_rng(seed)
    features, passable, goals, rewards = [], [], [], []
    trajs, actions, traj_map, terrain_of_map = [], [], [], []
    for t in range(n_terrains):
        terrain = generate_terrain(size, rng)
        feat = navigation_features(terrain, cell_size, clip_m)
        pas = terrain != BUILDING
        c = navigation_cost(feat, cost)
        reward = navigation_reward(feat, pas, cost)
        for goal, starts in sample_tasks(
            terrain,
            goals_per_terrain,
            paths_per_goal,
            min_separation_m / cell_size,
            rng,
            None if max_separation_m is None else max_separation_m / cell_size,
        ):
            m = len(features)
            g = np.zeros_like(pas)
            g[goal] = True
            features.append(feat)
            passable.append(pas)
            goals.append(g)
            rewards.append(reward)
            terrain_of_map.append(t)
            for s in starts:
                path = expert_path(pas, c, s, goal)
                trajs.append(path.astype(np.int64))
                actions.append(path_actions(path))
                traj_map.append(m)
    meta = terrain_meta(
        "navigation",
        seed,
        "undiscounted return to the goal (terminal); expert = least_cost_path under cost",
        cost,
        **{k: v for k, v in locals().items() if k in TERRAIN_PARAMETERS},
    )
    meta["terrain_names"] = list(TERRAIN_NAMES)
    if max_separation_m is not None:
        meta["parameters"]["max_separation_m"] = max_separation_m
    return GridDataset(
        **terrain_fields(features, passable, traj_map, terrain_of_map, cell_size, meta),
        trajectories=trajs,
        actions=actions,
        goals=goals,
        true_reward=rewards,
        origin=np.zeros((len(features), 2)),
        connectivity=CONNECTIVITY,
        invalid="mask",
        slip=0.0,
    )
