"""Least-cost paths on grid maps (Dijkstra via scipy.sparse.csgraph), with the GridMDP move rules.

The cost of a path is the sum of the costs of the cells it visits, start and goal included, so
the least-cost path maximises the return under reward = -cost (the planner's convention: a
reward is collected at every visited state). Moves are stay-free: 4- or 8-connected, no corner
cutting, impassable cells never entered. Costs must be positive for the path to be meaningful.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from deep_irl.mdp.moves import moves_for, valid_moves


def grid_graph(passable: np.ndarray, cost: np.ndarray, connectivity: int = 8) -> csr_matrix:
    """Sparse (S, S) graph: edge s -> s' for every valid move, weighted by cost[s']."""
    passable = np.asarray(passable, dtype=bool)
    cost = np.asarray(cost, dtype=np.float64)
    H, W = passable.shape
    flat = np.arange(H * W).reshape(H, W)
    moves = moves_for(connectivity)
    valid = valid_moves(passable, moves)  # (A, H, W), the GridMDP rule
    src, dst = [], []
    for a, (dr, dc) in enumerate(moves[1:], start=1):  # stay-free: 4 or 8 edges per cell
        s = flat[valid[a]]
        src.append(s)
        dst.append(s + dr * W + dc)
    src = np.concatenate(src)
    dst = np.concatenate(dst)
    w = cost.reshape(-1)[dst]
    # csgraph drops explicit zeros: keep zero-cost edges with a tiny positive weight.
    w = np.where(w > 0, w, 1e-12)
    return csr_matrix((w, (src, dst)), shape=(H * W, H * W))


def least_cost_path(
    passable: np.ndarray,
    cost: np.ndarray,
    start: Sequence[int],
    goal: Sequence[int],
    connectivity: int = 8,
) -> np.ndarray | None:
    """The least-cost path from ``start`` to ``goal`` as (L, 2) (row, col) cells, or None if the
    goal is unreachable. Raises ValueError for negative costs or off-map/impassable endpoints."""
    passable = np.asarray(passable, dtype=bool)
    cost = np.asarray(cost, dtype=np.float64)
    H, W = passable.shape
    if cost.shape != passable.shape:
        raise ValueError(f"cost shape {cost.shape} != map shape {passable.shape}")
    for name, (r, c) in (("start", start), ("goal", goal)):
        if not (0 <= r < H and 0 <= c < W):
            raise ValueError(f"{name} {(r, c)} is off the {H} x {W} map")
        if not passable[r, c]:
            raise ValueError(f"{name} {(r, c)} is on an impassable cell")
    if np.any(cost[passable] < 0) or not np.all(np.isfinite(cost[passable])):
        raise ValueError("costs of passable cells must be finite and non-negative")
    s0 = int(start[0]) * W + int(start[1])
    g = int(goal[0]) * W + int(goal[1])
    dist, pred = dijkstra(grid_graph(passable, cost, connectivity), indices=s0, return_predecessors=True)
    if not np.isfinite(dist[g]):
        return None
    path = [g]
    while path[-1] != s0:
        path.append(int(pred[path[-1]]))
    path = np.array(path[::-1])
    return np.stack([path // W, path % W], 1)


def path_cost(cost: np.ndarray, path: np.ndarray) -> float:
    """Sum of cell costs along ``path`` (start and goal included)."""
    return float(np.asarray(cost)[path[:, 0], path[:, 1]].sum())
