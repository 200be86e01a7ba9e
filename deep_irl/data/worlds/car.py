"""The car world: navigation terrain driven by a car-like robot on a (x, y, heading) state lattice.

Maps are the navigation world's procedural terrain (:func:`~deep_irl.data.worlds.navigation.
generate_terrain`, same features and hidden cell cost, docs/worlds.md). The car drives deep-irl's
own primitives (:func:`car_primitives`: 16 headings, minimum turning radius 1 m at 0.5 m cells,
straights and +-1-heading arcs, and their reverse copies: 6 per heading). The hidden cost of a
primitive p from pose s (:func:`~deep_irl.planning.search.primitive_costs`) is

    len(p) * mean true cell cost over its swept cells + w_true . (turn, reverse, |heading change|)

with ``w_true`` = :class:`CarPenalties` (turns cost extra, reversing much more). Each map is one
(terrain, goal cell) pair; the goal cell is terminal in any heading. Experts: from 1-3 start poses
(random heading, viable, at least ``min_separation_m`` from the goal) the exact least-cost
primitive sequence to the goal cell (Dijkstra over poses), which maximises the return under the
true lattice reward in the planner's semantics.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from deep_irl.data.pose_lattice import PoseLatticeDataset
from deep_irl.data.worlds.navigation import (
    BUILDING,
    TERRAIN_PARAMETERS,
    WATER,
    NavigationCost,
    generate_terrain,
    navigation_cost,
    navigation_features,
    terrain_fields,
    terrain_meta,
)
from deep_irl.mdp import StateLatticeMDP
from deep_irl.mdp.primitives import PrimitiveSet, generate_primitives
from deep_irl.planning.search import least_cost_pose_path, pose_graph, primitive_costs


@dataclass(frozen=True)
class CarPenalties:
    """The true primitive penalties (cost units per primitive; heading change per radian)."""

    turn: float = 0.5
    reverse: float = 4.0
    heading_change: float = 0.5

    def vector(self) -> np.ndarray:
        return np.array([self.turn, self.reverse, self.heading_change])


def car_primitives(resolution: float = 0.5) -> PrimitiveSet:
    """The car world's primitives: 16 headings, R = 1 m, +-1-heading turns, reverse copies."""
    return generate_primitives(16, 1.0, resolution, turns=(1,), reverse=True)


def make_car_lattice(
    n_terrains: int = 20,
    size: int = 24,
    goals_per_terrain: int = 4,
    paths_per_goal: tuple[int, int] = (1, 3),
    seed: int = 0,
    *,
    cell_size: float = 0.5,
    min_separation_m: float = 5.0,
    clip_m: float = 10.0,
    cost: NavigationCost | None = None,
    penalties: CarPenalties = CarPenalties(),
    primitives: PrimitiveSet | None = None,
) -> PoseLatticeDataset:
    """``n_terrains * goals_per_terrain`` (terrain, goal cell) maps with least-cost car paths."""
    cost = cost or NavigationCost()
    rng = np.random.default_rng(seed)
    prims = primitives or car_primitives(cell_size)
    w_true = penalties.vector()
    features, passable, goals, costs, group = [], [], [], [], []
    paths, traj_map = [], []
    K = prims.n_headings
    for t in range(n_terrains):
        terrain = generate_terrain(size, rng)
        feat = navigation_features(terrain, cell_size, clip_m)
        pas = terrain != BUILDING
        c = navigation_cost(feat, cost)
        edge = primitive_costs(c, prims, w_true)
        mdp = StateLatticeMDP(torch.from_numpy(pas), prims)
        state = mdp.state_mask[0].numpy()
        graph = pose_graph(mdp, 0, edge)
        ok_goal = np.argwhere((terrain != BUILDING) & (terrain != WATER) & state.any(0))
        made = 0
        for g in rng.permutation(len(ok_goal)):
            if made == goals_per_terrain:
                break
            goal = tuple(int(v) for v in ok_goal[g])
            gmask = np.zeros((K, size, size), dtype=bool)
            gmask[:, goal[0], goal[1]] = True
            starts = np.argwhere(
                state
                & (
                    np.hypot(*(np.indices((size, size)) - np.array(goal)[:, None, None])) * cell_size
                    >= min_separation_m
                )[None]
            )
            starts = starts[terrain[starts[:, 1], starts[:, 2]] != WATER]
            want = int(rng.integers(paths_per_goal[0], paths_per_goal[1] + 1))
            found = []
            for i in rng.permutation(len(starts))[: 8 * want]:
                if len(found) == want:
                    break
                k, r, cc = (int(v) for v in starts[i])
                res = least_cost_pose_path(mdp, 0, edge, (k * size + r) * size + cc, gmask, graph=graph)
                if res is None:
                    continue
                states, acts, _ = res
                kk, rr, ccs = states // (size * size), (states // size) % size, states % size
                found.append(np.stack([kk, rr, ccs, np.r_[acts, -1]], 1).astype(np.int64))
            if len(found) < paths_per_goal[0]:
                continue
            m = len(features)
            gc = np.zeros((size, size), dtype=bool)
            gc[goal] = True
            features.append(feat)
            passable.append(pas)
            goals.append(gc)
            costs.append(np.where(pas, c, 0.0))
            group.append(t)
            for p in found:
                paths.append(p)
                traj_map.append(m)
            made += 1
    meta = terrain_meta(
        "car_lattice",
        seed,
        "least-cost primitive sequence to the goal cell under the true lattice cost",
        cost,
        **{k: v for k, v in locals().items() if k in TERRAIN_PARAMETERS},
    )
    meta["penalties"] = asdict(penalties)
    return PoseLatticeDataset(
        **terrain_fields(features, passable, traj_map, group, cell_size, meta),
        primitives=prims,
        paths=paths,
        goal_cells=goals,
        true_cell_cost=costs,
        true_weights=w_true,
    )
