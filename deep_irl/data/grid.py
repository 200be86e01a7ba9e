"""Grid-map demonstrations (file kind ``grid``): N maps of per-cell features and paths of cells.

A :class:`GridDataset` holds N maps (features (C, H, W), passable, optional goals, optional true
reward, cell size and origin in metres) and variable-length trajectories (map index, cells as
(row, col), optional actions). Loading validates every array and every step (on the map,
passable, a valid move, not past a goal) and fails with a message naming the file, the item and
the fix; nothing is silently dropped. docs/data.md documents the keys.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from deep_irl.data.archive import Archive, DatasetError
from deep_irl.data.base import (
    MapDataset,
    PlannerInputs,
    map_arrays,
    pack,
    per_cell,
    register,
    write_npz,
)
from deep_irl.mdp import GridMDP, pad_maps
from deep_irl.mdp.moves import moves_for, steps_valid
from deep_irl.planning import PlannerSpec, Trajectories

# The arrays a grid file may hold (anything else is refused: a misspelt optional array would
# otherwise be dropped without a word).
GRID_KEYS = {
    "format_version", "kind", "feature_names", "feature_units", "map_shape", "features", "passable",
    "goals", "true_reward", "cell_size", "origin", "connectivity", "invalid", "slip", "map_group",
    "traj_map", "traj_offsets", "traj_cells", "action_offsets", "actions", "meta_json",
}  # fmt: skip


@register
@dataclass(kw_only=True)
class GridDataset(MapDataset):
    """Grid maps with demonstrations.

    Attributes:
        features: list of N float32 arrays (C, H_i, W_i).
        passable: list of N bool arrays (H_i, W_i).
        feature_names: C names, in channel order.
        trajectories: list of int arrays (L, 2) of (row, col) cells.
        traj_map: (n_traj,) map index of each trajectory.
        actions: optional list of int arrays (L or L - 1,) of action indices (-1: not recorded).
        goals: optional list of N bool arrays (H_i, W_i) of terminal cells.
        true_reward: optional list of N float arrays (H_i, W_i) (synthetic worlds; for EVD).
        cell_size: metres per cell (N,).
        origin: (N, 2) world (x, y) in metres of the lower-left corner of the map (ROS
            convention: row H - 1, column 0).
        connectivity, invalid, slip: the MDP the demonstrations move in.
        feature_units: optional C unit strings ("m", "1", ...).
        map_group: optional (N,) int group of each map (e.g. maps sharing a terrain that differ
            only in their goal): :meth:`split` keeps a group on one side.
        meta: free-form provenance (generator, seed, ...); JSON-serialisable values.
    """

    trajectories: list[np.ndarray]
    traj_map: np.ndarray
    actions: list[np.ndarray] | None = None
    goals: list[np.ndarray] | None = None
    true_reward: list[np.ndarray] | None = None
    connectivity: int = 8
    invalid: str = "mask"
    slip: float = 0.0

    kind = "grid"

    def __post_init__(self) -> None:
        self._map_arrays(default_cell_size=1.0)
        self.validate()

    # ------------------------------------------------------------------ basic facts
    @property
    def n_channels(self) -> int:
        return len(self.feature_names)

    @property
    def moves(self) -> tuple[tuple[int, int], ...]:
        return moves_for(4 if self.connectivity == 4 else 8)  # validate() refuses other values

    def __len__(self) -> int:
        return len(self.trajectories)

    def __repr__(self) -> str:
        return (
            f"GridDataset({self.source!r}: {self.n_maps} maps, {len(self)} trajectories, "
            f"channels {self.feature_names}, connectivity {self.connectivity}, invalid={self.invalid!r}, "
            f"slip={self.slip})"
        )

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Check shapes, dtypes, values and every trajectory step; raise :class:`DatasetError`."""
        n = self.n_maps
        if n == 0:
            self._fail("the dataset holds no maps", "Add at least one map.")
        if len(self.trajectories) == 0:
            self._fail("the dataset holds no trajectories", "Add at least one demonstration.")
        if self.connectivity not in (4, 8):
            self._fail(f"connectivity is {self.connectivity}", "Use 4 or 8.")
        if self.invalid not in ("mask", "stay"):
            self._fail(f"invalid is {self.invalid!r}", "Use 'mask' or 'stay'.")
        if not 0.0 <= float(self.slip) < 1.0:
            self._fail(f"slip is {self.slip}", "Use a probability in [0, 1).")
        if len(self.passable) != n:
            self._fail(f"{len(self.passable)} passable masks for {n} maps", "Give one mask per map.")
        self._check_feature_names(self.feature_units)
        for name, arrs in (("goals", self.goals), ("true_reward", self.true_reward)):
            if arrs is not None and len(arrs) != n:
                self._fail(f"{len(arrs)} {name} arrays for {n} maps", f"Give one {name} array per map.")
        if (
            self.cell_size.shape != (n,)
            or not np.all(np.isfinite(self.cell_size))
            or np.any(self.cell_size <= 0)
        ):
            self._fail("cell_size must be N positive finite numbers", "Give metres per cell for each map.")
        if self.origin.shape != (n, 2) or not np.all(np.isfinite(self.origin)):
            self._fail("origin must be (N, 2) finite metres", "Give the world (x, y) of each map's corner.")
        for i in range(n):
            p = self.passable[i]
            self._check_map(i, self.features[i], p)
            if self.goals is not None:
                g = self.goals[i]
                if g.dtype != bool or g.shape != p.shape:
                    self._fail(f"map {i}: goals must be a bool {p.shape} mask", "Fix the goals array.")
                if np.any(g & ~p):
                    r, c = np.argwhere(g & ~p)[0]
                    self._fail(f"map {i}: goal cell ({r}, {c}) is impassable", "Goals must be passable.")
            if self.true_reward is not None:
                tr = self.true_reward[i]
                if tr.shape != p.shape or not np.all(np.isfinite(tr)):
                    self._fail(f"map {i}: true_reward must be finite with shape {p.shape}", "Fix it.")
        if self.map_group is not None and self.map_group.shape != (n,):
            self._fail(
                f"map_group has {self.map_group.shape[0]} entries for {n} maps", "Give one group per map."
            )
        if self.traj_map.shape != (len(self.trajectories),):
            self._fail(
                f"{self.traj_map.shape[0]} map indices for {len(self.trajectories)} trajectories",
                "Give one map index per trajectory.",
            )
        if self.actions is not None and len(self.actions) != len(self.trajectories):
            self._fail(
                f"{len(self.actions)} action arrays for {len(self.trajectories)} trajectories", "Fix it."
            )
        for j in range(len(self.trajectories)):
            self._validate_trajectory(j)
        self._validate_goal_reach()

    def _validate_trajectory(self, j: int) -> None:
        cells = self.trajectories[j]
        m = int(self.traj_map[j])
        where = f"trajectory {j}"
        if not 0 <= m < self.n_maps:
            self._fail(f"{where} names map {m}, outside 0..{self.n_maps - 1}", "Fix its map index.")
        if not isinstance(cells, np.ndarray) or cells.ndim != 2 or cells.shape[1] != 2 or len(cells) == 0:
            self._fail(f"{where}: cells must be a non-empty (L, 2) array of (row, col)", "Fix its shape.")
        if not np.issubdtype(cells.dtype, np.integer):
            self._fail(f"{where}: cells have dtype {cells.dtype}", "Store cells as integers.")
        p = self.passable[m]
        H, W = p.shape
        goals = self.goals[m] if self.goals is not None else None
        # Vectorised over the steps; the first failing step is reported, with the checks in
        # the order a walk along the path would meet them (on the map, passable, not past a
        # goal, a valid move from the previous cell).
        L = len(cells)
        r, c = cells[:, 0], cells[:, 1]
        on_map = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        rc, cc = np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)
        passable = on_map & p[rc, cc]
        after_goal = np.zeros(L, dtype=bool)
        if goals is not None:
            after_goal[:-1] = passable[:-1] & goals[rc[:-1], cc[:-1]]
        move_ok = np.ones(L, dtype=bool)
        inside = passable[1:] & passable[:-1]
        if inside.any():
            k_in = np.flatnonzero(inside) + 1
            move_ok[k_in] = steps_valid(p, cells[k_in - 1], cells[k_in], self.connectivity)
        bad = ~on_map | ~passable | after_goal | ~move_ok
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            rk, ck = int(r[k]), int(c[k])
            if not on_map[k]:
                self._fail(
                    f"{where} step {k}: cell ({rk}, {ck}) is off map {m} of size {H} x {W}",
                    "Snap the path to the map or crop it.",
                )
            if not passable[k]:
                self._fail(f"{where} step {k}: cell ({rk}, {ck}) of map {m} is impassable", "Fix the path.")
            if after_goal[k]:
                self._fail(
                    f"{where} step {k}: the path continues after reaching goal ({rk}, {ck})",
                    "End trajectories at their goal.",
                )
            pr, pc = (int(x) for x in cells[k - 1])
            self._fail(
                f"{where} step {k}: move ({pr}, {pc}) -> ({rk}, {ck}) is not allowed with "
                f"{self.connectivity}-connectivity (no corner cutting)",
                "Densify the path into single valid moves.",
            )
        if self.actions is not None:
            acts = np.asarray(self.actions[j])
            if acts.ndim != 1 or len(acts) not in (L, L - 1):
                self._fail(
                    f"{where}: {len(acts)} actions for {L} cells", "Give one action per cell or one fewer."
                )
            A = len(self.moves)
            out_of_range = (acts != -1) & ((acts < 0) | (acts >= A))
            wrong = np.zeros(len(acts), dtype=bool)
            if self.slip == 0.0:
                n = min(len(acts), L - 1)  # actions followed by a recorded next cell
                a = acts[:n]
                moved = cells[1 : n + 1] - cells[:n]
                target = np.asarray(self.moves, dtype=np.int64)[np.clip(a, 0, A - 1)]
                mismatch = (moved != target).any(1)
                if self.invalid == "stay":
                    mismatch &= (moved != 0).any(1)
                wrong[:n] = (a != -1) & ~out_of_range[:n] & mismatch
            bad = out_of_range | wrong
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                a = int(acts[k])
                if out_of_range[k]:
                    self._fail(f"{where} step {k}: action {a} outside 0..{A - 1}", "Fix the action index.")
                self._fail(
                    f"{where} step {k}: action {a} {self.moves[a]} does not lead from "
                    f"{tuple(int(x) for x in cells[k])} to {tuple(int(x) for x in cells[k + 1])}",
                    "Fix the action or the cells.",
                )

    # ------------------------------------------------------------------ demonstrations cut short
    def incomplete(self) -> np.ndarray:
        """bool (n_traj,): the trajectory stops before a goal of its map (cut short: an e-stop, a
        recording that ended early). False on maps without goals."""
        out = np.zeros(len(self.trajectories), dtype=bool)
        if self.goals is None:
            return out
        for j, cells in enumerate(self.trajectories):
            g = self.goals[int(self.traj_map[j])]
            r, c = (int(x) for x in cells[-1])
            out[j] = g.any() and not g[r, c]
        return out

    def steps_left(self) -> np.ndarray:
        """int (n_traj,): the fewest moves from each trajectory's last cell to a goal of its map
        (0 for trajectories that end at a goal or on maps without goals; -1: no goal reachable)."""
        out = np.zeros(len(self.trajectories), dtype=np.int64)
        cut = np.flatnonzero(self.incomplete())
        if cut.size == 0:
            return out
        from deep_irl.data.reach import steps_to_goal

        maps = sorted({int(self.traj_map[j]) for j in cut})
        dist = steps_to_goal(self.mdp(maps)).numpy()
        pos = {m: k for k, m in enumerate(maps)}
        for j in cut:
            r, c = (int(x) for x in self.trajectories[j][-1])
            out[j] = dist[pos[int(self.traj_map[j])], r, c]
        return out

    def _validate_goal_reach(self) -> None:
        """A trajectory cut short must still be able to reach its map's goal (else no goal-conditioned
        model gives it a probability: its start is walled off from the goal)."""
        left = self.steps_left()
        bad = np.flatnonzero(left < 0)
        if bad.size:
            j = int(bad[0])
            m = int(self.traj_map[j])
            start = tuple(int(x) for x in self.trajectories[j][0])
            end = tuple(int(x) for x in self.trajectories[j][-1])
            goal = tuple(int(x) for x in np.argwhere(self.goals[m])[0])
            self._fail(
                f"trajectory {j} on map {m} stops at {end} before its goal {goal}, and no passable way leads "
                f"from it (or from its start {start}) to a goal: the start is walled off from the goal "
                f"({bad.size} such trajectories)",
                "Fix the map's passable mask or goal, or remove the trajectory.",
            )

    def keep_trajectories(self, keep: np.ndarray) -> GridDataset:
        """The same maps with only the trajectories where ``keep`` (bool (n_traj,)) is True."""
        idx = np.flatnonzero(np.asarray(keep, dtype=bool))
        return dataclasses.replace(
            self,
            trajectories=[self.trajectories[j] for j in idx],
            traj_map=self.traj_map[idx],
            actions=None if self.actions is None else [self.actions[j] for j in idx],
            meta=dict(self.meta),
        )

    # ------------------------------------------------------------------ subsets
    def subset(self, map_indices: Sequence[int]) -> GridDataset:
        """The maps ``map_indices`` (in that order) and their trajectories, re-indexed."""
        return self._map_subset(map_indices, ("goals", "true_reward"), ("trajectories", "actions"))

    # ------------------------------------------------------------------ tensors for the planner
    def mdp(self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu") -> GridMDP:
        """A padded :class:`GridMDP` of the maps ``map_indices`` (all by default)."""
        idx = range(self.n_maps) if map_indices is None else [int(i) for i in map_indices]
        passable = pad_maps([torch.from_numpy(self.passable[i]) for i in idx])
        goals = None
        if self.goals is not None:
            goals = pad_maps([torch.from_numpy(self.goals[i]) for i in idx])
        return GridMDP(
            passable.to(device),
            self.connectivity,
            self.invalid,
            self.slip,
            None if goals is None else goals.to(device),
        )

    def feature_tensor(
        self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"
    ) -> torch.Tensor:
        """Features of the maps as one padded (B, C, H, W) float32 tensor (padding holds 0)."""
        idx = range(self.n_maps) if map_indices is None else [int(i) for i in map_indices]
        return pad_maps([torch.from_numpy(self.features[i].astype(np.float32)) for i in idx], value=0.0).to(
            device
        )

    def true_reward_tensor(
        self, device: str | torch.device = "cpu", map_indices: Sequence[int] | None = None
    ) -> torch.Tensor | None:
        """True rewards (B, H, W) of the maps, padded with 0 (None without a true reward)."""
        if self.true_reward is None:
            return None
        idx = range(self.n_maps) if map_indices is None else [int(i) for i in map_indices]
        return pad_maps(
            [torch.from_numpy(self.true_reward[i].astype(np.float32)) for i in idx], value=0.0
        ).to(device)

    def cell_sizes(self) -> np.ndarray:
        return np.asarray(self.cell_size, dtype=np.float64)

    def planner_inputs(self, planner: PlannerSpec, device: str | torch.device = "cpu") -> PlannerInputs:
        """The maps as planner tensors; with ``planner.reach_goal``, every map with demonstrations
        needs a goal, and demonstrations that stop before it (cut short) are marked with the moves
        they still had to go (their horizon must leave room for them)."""
        out = super().planner_inputs(planner, device)
        if not planner.reach_goal:
            return out
        no_goal = sorted({int(m) for m in self.traj_map if not self.goals or not self.goals[int(m)].any()})
        if no_goal:
            self._fail(
                f"reach_goal=True but map {no_goal[0]} (of {len(no_goal)}) has demonstrations and no goal cell",
                "Give every map a goal, or plan without reach_goal.",
                ("reach_goal",),
            )
        cut = self.incomplete()
        if not cut.any():
            return out
        out.cut = torch.from_numpy(cut).to(device)
        out.steps_left = torch.from_numpy(self.steps_left()).to(device)
        if isinstance(planner.horizon, int):
            need = out.demos.lengths + out.steps_left
            if bool((need > planner.horizon).any()):
                j = int((need > planner.horizon).nonzero()[0])
                self._fail(
                    f"trajectory {j} stops {int(out.steps_left[j])} moves before its goal and needs a horizon "
                    f"of {int(need[j])} states, more than horizon={planner.horizon}",
                    "Plan with a longer horizon (or horizon=demos).",
                    ("horizon",),
                )
        return out

    def trajectory_tensor(
        self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"
    ) -> Trajectories:
        """The trajectories on the maps ``map_indices`` as :class:`Trajectories` (flat indices into
        the padded batch, map index = position in ``map_indices``)."""
        idx = list(range(self.n_maps)) if map_indices is None else [int(i) for i in map_indices]
        pos = {m: k for k, m in enumerate(idx)}
        W = max(self.passable[i].shape[1] for i in idx)
        states, batch, actions = [], [], []
        for j in range(len(self)):
            m = int(self.traj_map[j])
            if m not in pos:
                continue
            cells = self.trajectories[j]
            states.append((cells[:, 0] * W + cells[:, 1]).tolist())
            batch.append(pos[m])
            if self.actions is not None:
                actions.append(np.asarray(self.actions[j]).tolist())
        if not states:
            raise DatasetError(f"{self.source}: no trajectories on maps {idx}")
        return Trajectories.from_lists(states, batch, actions if self.actions is not None else None, device)

    # ------------------------------------------------------------------ disk
    def save(self, path: str | os.PathLike) -> None:
        """Write the dataset to ``path`` (.npz) atomically."""
        arrays = {
            **map_arrays(self, self.features, self.passable),
            "connectivity": np.array(self.connectivity),
            "invalid": np.array(self.invalid),
            "slip": np.array(float(self.slip)),
            "traj_map": self.traj_map,
            "traj_offsets": pack(self.trajectories)[0],
            "traj_cells": np.concatenate(self.trajectories).astype(np.int64),
        }
        for name, arr in (
            ("goals", per_cell(self.goals)),
            ("true_reward", per_cell(self.true_reward, np.float32)),
        ):
            if arr is not None:
                arrays[name] = arr
        if self.actions is not None:
            arrays["action_offsets"], arrays["actions"] = pack(self.actions)
        write_npz(path, "grid", self.meta, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, max_array_bytes: int | None = None) -> GridDataset:
        """Read and validate a dataset written by :meth:`save`: every array's dtype kind, shape and
        range is checked (before its data is read where the header tells), then :meth:`validate`."""
        with Archive(path, max_array_bytes) as a:
            a.check_header("grid", GRID_KEYS)
            maps = a.map_stack()
            fields = maps.fields()
            goals = maps.grid("goals", "b", optional=True)
            true_r = maps.grid("true_reward", "f", optional=True)
            connectivity = a.scalar("connectivity", "iu") if "connectivity" in a else 8
            invalid = a.scalar("invalid", "U") if "invalid" in a else "mask"
            slip = a.scalar("slip", "fiu") if "slip" in a else 0.0
            traj_map = a.array("traj_map", "iu", ndim=1, fix="Store map indices as integers.")
            cells = a.array("traj_cells", "iu", ndim=2, fix="Store cells as integer (row, col).")
            if cells.shape[1:] != (2,):
                a.fail(
                    f"traj_cells has shape {cells.shape}, expected (total, 2) (row, col)",
                    "Re-create the file.",
                )
            trajectories = a.sequences("traj_offsets", "traj_cells", len(traj_map), cells)
            actions = a.actions(len(traj_map))
        return cls(
            **fields,
            trajectories=trajectories,
            traj_map=traj_map,
            actions=actions,
            goals=maps.per_map(goals),
            true_reward=maps.per_map(true_r),
            connectivity=int(connectivity),
            invalid=str(invalid),
            slip=float(slip),
        )
