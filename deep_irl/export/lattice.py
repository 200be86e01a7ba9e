"""Planning a car's path with a lattice export alone: the learned cell cost (``reward.onnx``), the
primitive file it was trained with (``primitives.json``, checked against the model card's SHA-256
when the export is loaded) and the learned primitive penalties (the card's ``lattice`` entry).

The planner is Dijkstra over lattice poses (:func:`deep_irl.planning.search.least_cost_pose_path`):
the cheapest primitive sequence from a start pose (heading index, row, col) to a goal cell (any
heading), each primitive from pose (k, r, c) costing

    len(p) * mean learned cell cost over its swept cells + w . phi(p)

over the primitives the map allows (every swept cell free, docs/car_lattice.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from deep_irl.export.loader import RewardModel
from deep_irl.export.onnx_model import ExportError
from deep_irl.io.ros_map import world_to_cell
from deep_irl.mdp import StateLatticeMDP
from deep_irl.mdp.primitives import PrimitiveSet, read_primitives, wrap_angle
from deep_irl.planning.search import least_cost_pose_path, pose_path_cost, primitive_costs


@dataclass
class LatticePlan:
    """A plan on the lattice: ``steps`` (L, 4) rows (heading, row, col, action; last action -1) or
    None when the goal cannot be reached, its learned ``cost``, and what it was planned with."""

    steps: np.ndarray | None
    cost: float | None
    primitives: PrimitiveSet
    cell_cost: np.ndarray
    mdp: StateLatticeMDP
    edge_cost: np.ndarray

    def summary(self) -> dict:
        if self.steps is None:
            return {"reachable": False}
        used = self.primitives.table[self.steps[:-1, 0], self.steps[:-1, 3]]
        return {
            "reachable": True,
            "start": [int(v) for v in self.steps[0, :3]],
            "goal": [int(v) for v in self.steps[-1, 1:3]],
            "primitives": int(len(used)),
            "length_m": float(sum(self.primitives.primitives[int(p)].trajectory_length for p in used)),
            "learned_cost": float(self.cost),
            "turns": int(self.primitives.features[used, 0].sum()),
            "reverses": int(self.primitives.features[used, 1].sum()),
            "arrival_heading": int(self.steps[-1, 0]),
        }

    def cost_of(self, steps: np.ndarray) -> float:
        """The learned cost of another path (L, 4) on the same map (an expert's, to compare)."""
        _, H, W = self.mdp.state_shape
        flat = (steps[:, 0] * H + steps[:, 1]) * W + steps[:, 2]
        return pose_path_cost(self.mdp, self.edge_cost, flat, steps[:-1, 3])


def export_primitives(model: RewardModel) -> PrimitiveSet:
    """The primitive set of a lattice export (its ``primitives.json``, hash checked on load)."""
    if model.card.get("lattice") is None or model.primitives_path is None:
        raise ExportError(
            f"{model.path}: not a lattice export (the model card has no 'lattice' entry). Plan on a grid "
            "model's cost map instead (deep-irl-costmap, then deep-irl-plan costmap=...), or export a "
            "pose-lattice run (experiment=car_lattice)."
        )
    return read_primitives(model.primitives_path)


def primitive_weights(model: RewardModel) -> np.ndarray:
    """The learned penalties w in the order of the card's ``primitive_features``."""
    lat = model.card["lattice"]
    return np.array([float(lat["primitive_weights"][n]) for n in lat["primitive_features"]])


def pose_of(
    primitives: PrimitiveSet,
    x: float,
    y: float,
    yaw: float,
    origin: tuple[float, float],
    shape: tuple[int, int],
) -> tuple[int, int, int]:
    """A world pose (x, y metres, yaw radians) -> (heading index, row, col): its cell and the
    nearest lattice heading."""
    r, c = world_to_cell(x, y, primitives.grid_resolution, origin, shape)
    k = int(np.argmin(np.abs(wrap_angle(primitives.heading_angles - float(yaw)))))
    return k, int(r), int(c)


def plan_on_lattice(
    model: RewardModel,
    features: np.ndarray,
    passable: np.ndarray,
    start: tuple[int, int, int],
    goal: tuple[int, int],
    feature_names: list[str] | None = None,
) -> LatticePlan:
    """The least-cost primitive sequence from ``start`` (heading index, row, col) to the goal cell
    ``goal`` (row, col) on a map (features (C, H, W), passable (H, W)) under the export's reward.
    Raises ValueError naming the pose when the start is off the map, impassable or a dead end, or
    the goal is off the map or impassable."""
    prims = export_primitives(model)
    passable = np.asarray(passable, dtype=bool)
    H, W = passable.shape
    k, r, c = (int(v) for v in start)
    gr, gc = (int(v) for v in goal)
    if not 0 <= k < prims.n_headings:
        raise ValueError(f"start heading index {k} is outside 0..{prims.n_headings - 1}")
    for name, (rr, cc) in (("start", (r, c)), ("goal", (gr, gc))):
        if not (0 <= rr < H and 0 <= cc < W):
            raise ValueError(f"{name} cell ({rr}, {cc}) is off the {H} x {W} map")
        if not passable[rr, cc]:
            raise ValueError(f"{name} cell ({rr}, {cc}) is impassable")
    cost = model.cost(features, passable, feature_names=feature_names)
    cell = np.where(np.isfinite(cost), cost, 0.0)
    edge = primitive_costs(cell, prims, primitive_weights(model))
    g = np.zeros((H, W), dtype=bool)
    g[gr, gc] = True
    mdp = StateLatticeMDP(torch.from_numpy(passable), prims, goal_cells=torch.from_numpy(g))
    s0 = (k * H + r) * W + c
    if mdp.dead_end_maps():
        raise ValueError(f"on this map {mdp.dead_end_reason(0)}")
    if not bool(mdp.state_mask.reshape(-1)[s0]):
        raise ValueError(
            f"start pose (heading {k}, row {r}, col {c}) is a dead end on this map: no primitive sequence of "
            f"{prims.source} drives on from it (turn the car, or start elsewhere)"
        )
    res = least_cost_pose_path(mdp, 0, edge, s0, mdp.terminal[0].numpy())
    if res is None:
        return LatticePlan(None, None, prims, cell, mdp, edge)
    states, acts, total = res
    steps = np.stack([states // (H * W), (states // W) % H, states % W, np.r_[acts, -1]], 1)
    return LatticePlan(steps.astype(np.int64), float(total), prims, cell, mdp, edge)
