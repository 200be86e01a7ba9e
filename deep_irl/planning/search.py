"""Least-cost search, in one place: grid maps, cost maps and a car's pose lattice (exact
Dijkstra via scipy.sparse.csgraph).

Grids and cost maps: the cost of a path is the sum of the costs of the cells it visits, start and
goal included, so the least-cost path maximises the return under reward = -cost (the planner's
convention: a reward is collected at every visited state). Moves are stay-free: 4- or
8-connected with the GridMDP rule (no corner cutting), impassable cells never entered. Costs
must be non-negative. A cost map marks impassable cells with inf (:func:`least_cost_path_on_costs`).

Pose lattices: the cost of a primitive p from pose (k, r, c) is the lattice reward's negative
(docs/car_lattice.md)

    cost(s, p) = len(p) * mean cell cost over p's swept cells + w . phi(p)

:func:`primitive_costs` evaluates it for a cell cost map; :func:`least_cost_pose_path` finds the
cheapest primitive sequence from a start pose to any pose of a goal set, over the primitives the
:class:`~deep_irl.mdp.StateLatticeMDP` makes available (swept cells passable, viable poses). It
serves the car world's experts, the evaluation of learned rewards, bag snapping, drivability
checks and planning on an export.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from deep_irl.mdp import GridMDP, StateLatticeMDP
from deep_irl.mdp.moves import moves_for, valid_moves
from deep_irl.mdp.primitives import PrimitiveSet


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


def least_cost_path_on_costs(
    cost: np.ndarray, start: Sequence[int], goal: Sequence[int], connectivity: int = 8
) -> np.ndarray | None:
    """:func:`least_cost_path` on a cost map whose impassable cells hold inf (a cost map's
    convention, :mod:`deep_irl.export.costmap`)."""
    cost = np.asarray(cost, dtype=np.float64)
    passable = np.isfinite(cost)
    return least_cost_path(passable, np.where(passable, cost, 0.0), start, goal, connectivity)


def path_cost(cost: np.ndarray, path: np.ndarray) -> float:
    """Sum of cell costs along a grid ``path`` (start and goal included)."""
    return float(np.asarray(cost)[path[:, 0], path[:, 1]].sum())


def mdp_graph(mdp: GridMDP, b: int, cost: np.ndarray) -> csr_matrix:
    """Sparse (S, S) graph of map ``b`` of a deterministic :class:`GridMDP`: an edge s -> s' for
    every move (not *stay*) an agent may choose in s, none out of a terminal state, weighted by
    ``cost[s']`` (H, W), what entering s' costs. Non-negative costs."""
    if not mdp.deterministic:
        raise ValueError("mdp_graph needs a deterministic GridMDP")
    H, W = mdp.state_shape
    moves = mdp.available[b] & mdp.valid[b]  # an invalid move that stays put is no edge
    live = (mdp.state_mask[b] & ~mdp.terminal[b]).cpu().numpy()
    flat = np.arange(H * W).reshape(H, W)
    src, dst = [], []
    for a, (dr, dc) in enumerate(mdp.moves):
        if (dr, dc) == (0, 0):
            continue
        s = flat[moves[a].cpu().numpy() & live]
        src.append(s)
        dst.append(s + dr * W + dc)
    src, dst = np.concatenate(src), np.concatenate(dst)
    w = np.asarray(cost, dtype=np.float64).reshape(-1)[dst]
    # csgraph drops explicit zeros: keep zero-cost edges with a tiny positive weight.
    return csr_matrix((np.where(w > 0, w, 1e-12), (src, dst)), shape=(H * W, H * W))


def least_cost_to_goal(graph: csr_matrix, start: int, terminals: np.ndarray) -> np.ndarray | None:
    """The least-cost path (flat states, start first) from ``start`` to the nearest of the flat
    states ``terminals`` on a graph of :func:`mdp_graph`, or None when none can be reached."""
    dist, pred = dijkstra(graph, indices=int(start), return_predecessors=True)
    if not len(terminals) or not np.isfinite(dist[terminals]).any():
        return None
    path = [int(terminals[np.argmin(dist[terminals])])]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    return np.array(path[::-1], dtype=np.int64)


# ---------------------------------------------------------------------- pose lattices


def primitive_costs(cell_cost: np.ndarray, primitives: PrimitiveSet, weights: np.ndarray) -> np.ndarray:
    """cost (P, H, W) of each primitive from each cell (cells it would sweep off the map count 0;
    such primitives are unavailable anyway)."""
    cost = np.asarray(cell_cost, dtype=np.float64)
    H, W = cost.shape
    m = primitives.margin
    cp = np.pad(cost, m)
    out = np.empty((len(primitives), H, W))
    pen = primitives.features @ np.asarray(weights, dtype=np.float64)
    for p, cells in enumerate(primitives.swept):
        acc = np.zeros((H, W))
        for dr, dc in cells.tolist():
            acc += cp[m + dr : m + dr + H, m + dc : m + dc + W]
        out[p] = primitives.length_cells[p] * acc / len(cells) + pen[p]
    return out


def pose_graph(mdp: StateLatticeMDP, b: int, edge_cost: np.ndarray) -> tuple[csr_matrix, dict]:
    """Sparse (S, S) graph of map ``b``'s available primitives weighted by ``edge_cost`` (P, H, W),
    the cheapest primitive per (pose, next pose); and {(src, dst): action} for path recovery."""
    K, H, W = mdp.state_shape
    avail = mdp.available[b].cpu().numpy()  # (A, K, H, W)
    table = mdp.primitive_index()
    src, dst, w, act = [], [], [], []
    rr, cc = np.mgrid[0:H, 0:W]
    for k in range(K):
        for a in range(mdp.n_actions):
            p = int(table[k, a])
            ok = avail[a, k]
            if not ok.any():
                continue
            r, c = rr[ok], cc[ok]
            if p < 0:  # stay: no progress, never on a least-cost path
                continue
            dr, dc = mdp.primitives.end_offset[p]
            k2 = int(mdp.primitives.end[p])
            src.append((k * H + r) * W + c)
            dst.append((k2 * H + r + dr) * W + c + dc)
            w.append(edge_cost[p][ok])
            act.append(np.full(len(r), a))
    src, dst, w, act = (np.concatenate(x) for x in (src, dst, w, act))
    order = np.lexsort((w, dst, src))  # cheapest first within each (src, dst)
    src, dst, w, act = src[order], dst[order], w[order], act[order]
    first = np.r_[True, (np.diff(src) != 0) | (np.diff(dst) != 0)]
    src, dst, w, act = src[first], dst[first], w[first], act[first]
    S = K * H * W
    # csgraph drops explicit zeros: keep zero-cost edges with a tiny positive weight.
    graph = csr_matrix((np.where(w > 0, w, 1e-12), (src, dst)), shape=(S, S))
    actions = {(int(s), int(d)): int(a) for s, d, a in zip(src, dst, act, strict=True)}
    return graph, actions


def least_cost_pose_path(
    mdp: StateLatticeMDP,
    b: int,
    edge_cost: np.ndarray,
    start: int,
    goal: np.ndarray,
    graph: tuple[csr_matrix, dict] | None = None,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The cheapest path from flat pose ``start`` to any pose in ``goal`` (bool (K, H, W) or flat
    indices) on map ``b``: (states (L,), actions (L - 1,), cost), or None when unreachable."""
    if np.any(edge_cost[np.isfinite(edge_cost)] < 0):
        raise ValueError("primitive costs must be non-negative for least-cost paths")
    g, actions = graph if graph is not None else pose_graph(mdp, b, edge_cost)
    goal = np.asarray(goal)
    targets = np.flatnonzero(goal.reshape(-1)) if goal.dtype == bool else goal.reshape(-1)
    dist, pred = dijkstra(g, indices=int(start), return_predecessors=True)
    if not len(targets) or not np.isfinite(dist[targets]).any():
        return None
    end = int(targets[np.argmin(dist[targets])])
    path = [end]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    path = np.array(path[::-1], dtype=np.int64)
    acts = np.array(
        [actions[(int(s), int(d))] for s, d in zip(path[:-1], path[1:], strict=True)], dtype=np.int64
    )
    return path, acts, pose_path_cost(mdp, edge_cost, path, acts)


def pose_path_cost(
    mdp: StateLatticeMDP, edge_cost: np.ndarray, states: np.ndarray, actions: np.ndarray
) -> float:
    """Sum of ``edge_cost`` (P, H, W) along a lattice path (flat states, actions)."""
    _, H, W = mdp.state_shape
    table = mdp.primitive_index()
    s = np.asarray(states[: len(actions)], dtype=np.int64)
    p = table[s // (H * W), np.asarray(actions, dtype=np.int64)]
    return float(edge_cost[p, (s // W) % H, s % W].sum())
