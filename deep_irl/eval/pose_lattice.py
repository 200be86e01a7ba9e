"""Held-out path metrics of a pose-lattice reward (docs/metrics.md), and the drivability of grid
paths by a car.

For each held-out demonstration the learned reward plans the least-cost primitive sequence from
the demonstration's start pose to its goal (Dijkstra over poses on cost = -reward, exact). Then:

* ``success_rate``: the plan reaches the goal and its *true* cost is within ``success_tolerance``
  (10%) of the expert's; ``reach_rate``, ``true_cost_excess`` as for grids;
* ``mhd_cells`` / ``mhd_m``: modified Hausdorff distance between the cells the planned and the
  expert path sweep (over (x, y));
* ``heading_error_deg``: |planned - expert heading| at arrival (goal cells allow any heading);
* ``turn_share`` / ``reverse_share`` of the planned primitives and the experts' (``expert_...``);
* ``nll``, ``visitation_l1`` (state visitations), and the learned ``primitive_weight/<name>``.

:func:`drivable` says whether a car with the lattice's turning radius can follow a grid path.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.ndimage import binary_dilation

from deep_irl.data import PoseLatticeDataset
from deep_irl.eval.metrics import modified_hausdorff
from deep_irl.mdp import StateLatticeMDP
from deep_irl.mdp.primitives import PrimitiveSet, wrap_angle
from deep_irl.planning.search import least_cost_pose_path, pose_graph, pose_path_cost, primitive_costs


def edge_costs(mdp: StateLatticeMDP, reward: torch.Tensor) -> np.ndarray:
    """(B, P, H, W) primitive costs -reward(s, a) for Dijkstra (clamped at 0)."""
    R = reward.detach().double().cpu().numpy()
    B = R.shape[0]
    _, H, W = mdp.state_shape
    table = mdp.primitive_index()
    out = np.zeros((B, len(mdp.primitives), H, W))
    for k in range(table.shape[0]):
        for a in range(table.shape[1]):
            if table[k, a] >= 0:
                out[:, table[k, a]] = np.maximum(-R[:, a, k], 0.0)
    return out


class PosePathMetrics:
    """The planned-path metrics of held-out pose-lattice demonstrations (module docstring),
    accumulated batch by batch (:meth:`add`) and summarised by :meth:`results`."""

    def __init__(self, dataset: PoseLatticeDataset, success_tolerance: float = 0.1) -> None:
        self.ds, self.tol = dataset, success_tolerance
        self.rows: dict[str, list] = {
            k: [] for k in ("ok", "good", "excess", "mhd", "mhd_m", "head", "turn", "rev", "eturn", "erev")
        }

    @torch.no_grad()
    def add(self, b, reward: torch.Tensor) -> None:
        """Plan every demonstration of batch ``b`` under ``reward`` and compare with the expert's."""
        ds, rows, prims = self.ds, self.rows, self.ds.primitives
        learned = edge_costs(b.mdp, reward)
        _, H, W = b.mdp.state_shape
        graphs: dict[int, tuple] = {}
        for i in range(len(b.demos)):
            bi = int(b.demos.batch[i])
            m = int(b.index[bi])
            L = int(b.demos.lengths[i])
            states = b.demos.states[i, :L].cpu().numpy()
            acts = b.demos.actions[i, : L - 1].cpu().numpy()
            goal = b.mdp.terminal[bi].cpu().numpy()
            if bi not in graphs:
                graphs[bi] = pose_graph(b.mdp, bi, learned[bi])
            res = least_cost_pose_path(b.mdp, bi, learned[bi], int(states[0]), goal, graph=graphs[bi])
            expert_path = _steps(states, acts, H, W)
            e_cells = ds.swept_cells(expert_path, m)
            e_prims = prims.table[expert_path[:-1, 0], expert_path[:-1, 3]]
            rows["eturn"].append(prims.features[e_prims, 0].mean())
            rows["erev"].append(prims.features[e_prims, 1].mean())
            if res is None:
                rows["ok"].append(False)
                rows["good"].append(False)
                continue
            p_states, p_acts, _ = res
            planned = _steps(p_states, p_acts, H, W)
            p_cells = ds.swept_cells(planned, m)
            p_prims = prims.table[planned[:-1, 0], planned[:-1, 3]]
            mhd = modified_hausdorff(p_cells, e_cells)
            rows["ok"].append(True)
            rows["mhd"].append(mhd)
            rows["mhd_m"].append(mhd * float(ds.cell_size[m]))
            rows["turn"].append(prims.features[p_prims, 0].mean())
            rows["rev"].append(prims.features[p_prims, 1].mean())
            dth = wrap_angle(prims.heading_angles[planned[-1, 0]] - prims.heading_angles[expert_path[-1, 0]])
            rows["head"].append(abs(float(np.degrees(dth))))
            good = True
            if ds.true_cell_cost is not None and ds.true_weights is not None:
                true = _true_costs(ds, m, b.mdp.state_shape[1:])
                c_plan = pose_path_cost(b.mdp, true, p_states, p_acts)
                c_exp = pose_path_cost(b.mdp, true, states, acts)
                excess = c_plan / c_exp - 1.0 if c_exp > 0 else 0.0
                rows["excess"].append(excess)
                good = excess <= self.tol
            rows["good"].append(good)

    def results(self) -> dict:
        rows, out = self.rows, {}
        if not rows["ok"]:
            return out
        out["success_rate"] = float(np.mean(rows["good"]))
        out["reach_rate"] = float(np.mean(rows["ok"]))
        for key, name in (
            ("excess", "true_cost_excess"),
            ("mhd", "mhd_cells"),
            ("mhd_m", "mhd_m"),
            ("head", "heading_error_deg"),
            ("turn", "turn_share"),
            ("rev", "reverse_share"),
            ("eturn", "expert_turn_share"),
            ("erev", "expert_reverse_share"),
        ):
            if rows[key]:
                out[name] = float(np.mean(rows[key]))
        return out


def _steps(states: np.ndarray, acts: np.ndarray, H: int, W: int) -> np.ndarray:
    """Flat poses + actions -> (L, 4) rows (heading, row, col, action)."""
    states = np.asarray(states, dtype=np.int64)
    return np.stack([states // (H * W), (states // W) % H, states % W, np.r_[acts, -1]], 1)


def _true_costs(ds, m: int, shape: tuple[int, int]) -> np.ndarray:
    """The hidden primitive costs (P, H, W) of map ``m``, padded to the batch's (H, W)."""
    c = np.zeros(shape)
    tc = ds.true_cell_cost[m]
    c[: tc.shape[0], : tc.shape[1]] = tc
    return primitive_costs(c, ds.primitives, ds.true_weights)


def drivable(
    passable: np.ndarray,
    cells: np.ndarray,
    primitives: PrimitiveSet,
    start_heading: int,
    goal_cell: tuple[int, int],
    tube: int = 1,
) -> bool:
    """Whether a car can follow a grid path: some primitive sequence from (start_heading, first
    cell) reaches the goal cell (any heading) while every swept cell stays within ``tube`` cells
    (Chebyshev) of the path's cells."""
    cells = np.asarray(cells, dtype=np.int64)
    corridor = np.zeros(passable.shape, dtype=bool)
    corridor[cells[:, 0], cells[:, 1]] = True
    if tube > 0:
        corridor = binary_dilation(corridor, np.ones((3, 3), dtype=bool), iterations=tube)
    corridor &= passable
    goal = np.zeros(passable.shape, dtype=bool)
    goal[goal_cell] = True
    r0, c0 = (int(v) for v in cells[0])
    if not corridor[goal_cell]:
        return False
    mdp = StateLatticeMDP(torch.from_numpy(corridor), primitives, goal_cells=torch.from_numpy(goal))
    H, W = passable.shape
    start = (start_heading * H + r0) * W + c0
    if not bool(mdp.state_mask.reshape(-1)[start]):
        return False
    edge = np.ones((len(primitives), H, W))
    return least_cost_pose_path(mdp, 0, edge, start, mdp.terminal[0].numpy()) is not None
