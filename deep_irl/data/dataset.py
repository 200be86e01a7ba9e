"""Demonstration datasets: one versioned ``.npz`` format for grid maps and for lattices.

A :class:`GridDataset` holds N maps (features (C, H, W), passable, optional goals, optional true
reward, cell size and origin in metres) and variable-length trajectories (map index, cells as
(row, col), optional actions). A :class:`LatticeDataset` holds N lattices (node features (S, F),
a deterministic next-state table (S, A), available actions, terminal nodes) and decisions
(lattice index, node sequence, actions). docs/data.md documents the keys.

Loading validates everything and fails with a message naming the file, the item and the fix;
nothing is silently dropped. Both datasets convert to the planner's tensors
(:class:`~deep_irl.mdp.GridMDP` / :class:`~deep_irl.mdp.TabularMDP` and
:class:`~deep_irl.planning.Trajectories`) for any subset of maps.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from deep_irl.data.archive import Archive, DatasetError
from deep_irl.files import atomic_write
from deep_irl.mdp import GridMDP, TabularMDP, pad_maps
from deep_irl.mdp.moves import moves_for, steps_valid
from deep_irl.planning import Trajectories

FORMAT_VERSION = 1
#: Further dataset kinds by their file's ``kind`` (modules of this package register themselves).
KINDS: dict[str, type] = {}

# The arrays each kind of file may hold (anything else is refused: a misspelt optional array
# would otherwise be dropped without a word).
GRID_KEYS = {
    "format_version", "kind", "feature_names", "feature_units", "map_shape", "features", "passable",
    "goals", "true_reward", "cell_size", "origin", "connectivity", "invalid", "slip", "map_group",
    "traj_map", "traj_offsets", "traj_cells", "action_offsets", "actions", "meta_json",
}  # fmt: skip
LATTICE_KEYS = {
    "format_version", "kind", "node_features", "next_state", "available", "terminal", "feature_names",
    "action_names", "true_reward", "map_group", "traj_map", "traj_offsets", "traj_nodes",
    "action_offsets", "actions", "meta_json",
}  # fmt: skip


def _index_array(values, what: str, source: str) -> np.ndarray:
    """Map indices as int64, refusing floats and bools (0.99999994 must not become map 0)."""
    a = np.asarray(values)
    if a.size and a.dtype.kind not in "iu":
        raise DatasetError(
            f"{source}: {what} has dtype {a.dtype}, expected integers. Store indices as integers."
        )
    return a.astype(np.int64).reshape(-1)


@dataclass
class GridDataset:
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

    features: list[np.ndarray]
    passable: list[np.ndarray]
    feature_names: list[str]
    trajectories: list[np.ndarray]
    traj_map: np.ndarray
    actions: list[np.ndarray] | None = None
    goals: list[np.ndarray] | None = None
    true_reward: list[np.ndarray] | None = None
    cell_size: np.ndarray | None = None
    origin: np.ndarray | None = None
    connectivity: int = 8
    invalid: str = "mask"
    slip: float = 0.0
    feature_units: list[str] | None = None
    map_group: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    source: str = "<memory>"

    def __post_init__(self) -> None:
        n = len(self.features)
        if self.map_group is not None:
            self.map_group = _index_array(self.map_group, "map_group", self.source)
        self.traj_map = _index_array(self.traj_map, "traj_map", self.source)
        if self.cell_size is None:
            self.cell_size = np.ones(n)
        if self.origin is None:
            self.origin = np.zeros((n, 2))
        self.cell_size = np.asarray(self.cell_size, dtype=np.float64).reshape(-1)
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(-1, 2)
        self.validate()

    # ------------------------------------------------------------------ basic facts
    @property
    def n_maps(self) -> int:
        return len(self.features)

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
    def _fail(self, what: str, fix: str) -> None:
        raise DatasetError(f"{self.source}: {what}. {fix}")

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
        C = len(self.feature_names)
        if C == 0:
            self._fail("the dataset has no feature channels", "Give at least one feature channel.")
        if len(set(self.feature_names)) != C:
            self._fail(f"duplicate feature names {self.feature_names}", "Name each channel once.")
        if self.feature_units is not None and len(self.feature_units) != C:
            self._fail(
                f"{len(self.feature_units)} feature units for {C} channels", "Give one unit per channel."
            )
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
            f, p = self.features[i], self.passable[i]
            if not isinstance(f, np.ndarray) or f.ndim != 3 or f.shape[0] != C:
                self._fail(
                    f"map {i}: features have shape {getattr(f, 'shape', None)}, expected ({C}, H, W)",
                    "Store features channel-first, one channel per feature name.",
                )
            if not np.issubdtype(f.dtype, np.floating):
                self._fail(f"map {i}: features have dtype {f.dtype}", "Store features as float32.")
            if not np.all(np.isfinite(f)):
                c, r, col = np.argwhere(~np.isfinite(f))[0]
                self._fail(
                    f"map {i}: feature {self.feature_names[c]!r} is {f[c, r, col]} at cell ({r}, {col})",
                    "Replace NaN/inf features (e.g. clip distances) before saving.",
                )
            if not isinstance(p, np.ndarray) or p.dtype != bool or p.shape != f.shape[1:]:
                self._fail(
                    f"map {i}: passable has shape {getattr(p, 'shape', None)} and dtype "
                    f"{getattr(p, 'dtype', None)}, expected bool {f.shape[1:]}",
                    "Give a bool mask of the map's size.",
                )
            if not p.any():
                self._fail(f"map {i} has no passable cell", "Remove the map or fix its mask.")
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
        idx = [int(i) for i in map_indices]
        new_index = {m: k for k, m in enumerate(idx)}
        keep = [j for j in range(len(self)) if int(self.traj_map[j]) in new_index]
        pick = lambda xs: None if xs is None else [xs[i] for i in idx]  # noqa: E731
        return GridDataset(
            features=[self.features[i] for i in idx],
            passable=[self.passable[i] for i in idx],
            feature_names=list(self.feature_names),
            trajectories=[self.trajectories[j] for j in keep],
            traj_map=np.array([new_index[int(self.traj_map[j])] for j in keep], dtype=np.int64),
            actions=None if self.actions is None else [self.actions[j] for j in keep],
            goals=pick(self.goals),
            true_reward=pick(self.true_reward),
            cell_size=self.cell_size[idx],
            origin=self.origin[idx],
            connectivity=self.connectivity,
            invalid=self.invalid,
            slip=self.slip,
            feature_units=self.feature_units,
            map_group=None if self.map_group is None else self.map_group[idx],
            meta=dict(self.meta),
            source=self.source,
        )

    def split(self, fractions: Sequence[float] = (0.7, 0.15, 0.15), seed: int = 0) -> tuple[GridDataset, ...]:
        """Split *by map* (no map is shared between parts), shuffled with ``seed``; with
        ``map_group``, by group (maps of one group stay on one side)."""
        return tuple(self.subset(ix) for ix in self.split_maps(fractions, seed))

    def split_maps(self, fractions: Sequence[float] = (0.7, 0.15, 0.15), seed: int = 0) -> list[list[int]]:
        """The map indices of each part of :meth:`split` (same fractions and seed, same parts)."""
        return _group_split(self.n_maps, self.map_group, fractions, seed)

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

    def reward_tensor(self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"):
        """True rewards (B, H, W) of the maps, padded with 0 (None without a true reward)."""
        if self.true_reward is None:
            return None
        idx = range(self.n_maps) if map_indices is None else [int(i) for i in map_indices]
        return pad_maps(
            [torch.from_numpy(self.true_reward[i].astype(np.float32)) for i in idx], value=0.0
        ).to(device)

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
        n = self.n_maps
        shapes = np.array([p.shape for p in self.passable], dtype=np.int64)
        arrays = {
            "format_version": np.array(FORMAT_VERSION),
            "kind": np.array("grid"),
            "feature_names": np.array(self.feature_names, dtype=str),
            "map_shape": shapes,
            "features": pad_maps(
                [torch.from_numpy(f.astype(np.float32)) for f in self.features], 0.0
            ).numpy(),
            "passable": pad_maps([torch.from_numpy(p) for p in self.passable]).numpy(),
            "cell_size": self.cell_size,
            "origin": self.origin,
            "connectivity": np.array(self.connectivity),
            "invalid": np.array(self.invalid),
            "slip": np.array(float(self.slip)),
            "traj_map": self.traj_map,
            "traj_offsets": np.cumsum([0] + [len(t) for t in self.trajectories]).astype(np.int64),
            "traj_cells": np.concatenate(self.trajectories).astype(np.int64),
            "meta_json": np.array(_json_dumps(self.meta)),
        }
        if self.goals is not None:
            arrays["goals"] = pad_maps([torch.from_numpy(g) for g in self.goals]).numpy()
        if self.true_reward is not None:
            arrays["true_reward"] = pad_maps(
                [torch.from_numpy(r.astype(np.float32)) for r in self.true_reward], 0.0
            ).numpy()
        if self.feature_units is not None:
            arrays["feature_units"] = np.array(self.feature_units, dtype=str)
        if self.map_group is not None:
            arrays["map_group"] = self.map_group
        if self.actions is not None:
            arrays["action_offsets"], arrays["actions"] = _pack(self.actions)
        assert arrays["features"].shape[0] == n
        atomic_savez(path, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, max_array_bytes: int | None = None) -> GridDataset:
        """Read and validate a dataset written by :meth:`save`: every array's dtype kind, shape and
        range is checked (before its data is read where the header tells), then :meth:`validate`."""
        with Archive(path, max_array_bytes) as a:
            name = a.path
            _check_header(a, "grid", GRID_KEYS)
            names = a.strings("feature_names")
            C = len(names)
            shapes = a.array("map_shape", "iu", ndim=2, fix="Give (H, W) of each map as integers.")
            n = len(shapes)
            if shapes.shape[1:] != (2,):
                a.fail(f"map_shape has shape {shapes.shape}, expected (N, 2)", "Give (H, W) of each map.")
            feats = a.array("features", "f", ndim=4, fix="Store features as float32 (N, C, H, W).")
            if feats.shape[:2] != (n, C):
                a.fail(
                    f"features have shape {feats.shape}, expected ({n}, {C}, H, W) for {n} maps of {C} "
                    f"channels {names}",
                    "Store one (C, H, W) block per map, channels in feature_names order.",
                )
            H, W = feats.shape[2:]
            grid = lambda key, kinds: _grid_array(a, key, kinds, (n, H, W))  # noqa: E731
            pas = grid("passable", "b")
            bad = np.flatnonzero(
                (shapes[:, 0] < 1) | (shapes[:, 0] > H) | (shapes[:, 1] < 1) | (shapes[:, 1] > W)
            )
            if bad.size:
                i = int(bad[0])
                a.fail(
                    f"map_shape[{i}] = {tuple(int(x) for x in shapes[i])} is outside 1..{H} x 1..{W} "
                    "(the padded arrays' size)",
                    "Give each map's true (H, W); negative or oversized shapes would crop or misread it.",
                )
            goals = grid("goals", "b") if "goals" in a else None
            true_r = grid("true_reward", "f") if "true_reward" in a else None
            per_map = lambda key, kinds, shape: _checked(a, key, kinds, shape) if key in a else None  # noqa: E731
            cell_size = per_map("cell_size", "fiu", (n,))
            origin = per_map("origin", "fiu", (n, 2))
            map_group = per_map("map_group", "iu", (n,))
            units = a.strings("feature_units", C) if "feature_units" in a else None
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
            offsets = a.offsets("traj_offsets", "traj_cells", len(traj_map), len(cells))
            actions = _load_actions(a, len(traj_map))
            meta = a.json("meta_json") if "meta_json" in a else {}
        crop = lambda arr, i: arr[..., : shapes[i][0], : shapes[i][1]]  # noqa: E731
        return cls(
            features=[crop(feats[i], i) for i in range(n)],
            passable=[crop(pas[i], i) for i in range(n)],
            feature_names=names,
            trajectories=_unpack(offsets, cells),
            traj_map=traj_map,
            actions=actions,
            goals=None if goals is None else [crop(goals[i], i) for i in range(n)],
            true_reward=None if true_r is None else [crop(true_r[i], i) for i in range(n)],
            cell_size=cell_size,
            origin=origin,
            connectivity=int(connectivity),
            invalid=str(invalid),
            slip=float(slip),
            feature_units=units,
            map_group=map_group,
            meta=meta,
            source=name,
        )


@dataclass
class LatticeDataset:
    """Lattices (finite MDPs) with decisions, e.g. highway-env's time-to-collision lattice.

    Attributes:
        node_features: float32 (N, S, F).
        next_state: int (N, S, A) deterministic successor table.
        available: bool (N, S, A); terminal: bool (N, S).
        feature_names: F names.
        trajectories: list of int arrays (L,) of node indices (a decision from the root is L = 1
            or 2: the root, then the node the action led to).
        traj_map: (n_traj,) lattice index of each trajectory.
        actions: list of int arrays (L or L - 1,) of actions (-1: not recorded).
        true_reward: optional float (N, S) (e.g. the environment's reward on each node).
        action_names: A names.
        extras: named per-lattice arrays (N, ...) (e.g. outcome, speed, crashed).
        map_group: optional (N,) int group of each lattice (e.g. its episode: decisions of one
            episode are correlated): :meth:`split` keeps a group on one side.
        meta: provenance.
    """

    node_features: np.ndarray
    next_state: np.ndarray
    available: np.ndarray
    terminal: np.ndarray
    feature_names: list[str]
    trajectories: list[np.ndarray]
    traj_map: np.ndarray
    actions: list[np.ndarray] | None = None
    true_reward: np.ndarray | None = None
    action_names: list[str] | None = None
    extras: dict = field(default_factory=dict)
    map_group: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    source: str = "<memory>"

    def __post_init__(self) -> None:
        self.traj_map = _index_array(self.traj_map, "traj_map", self.source)
        if self.map_group is not None:
            self.map_group = _index_array(self.map_group, "map_group", self.source)
        self.validate()

    @property
    def n_maps(self) -> int:
        return self.node_features.shape[0]

    def __len__(self) -> int:
        return len(self.trajectories)

    def __repr__(self) -> str:
        N, S, F = self.node_features.shape
        return (
            f"LatticeDataset({self.source!r}: {N} lattices of {S} nodes, {F} features, {len(self)} decisions)"
        )

    def _fail(self, what: str, fix: str) -> None:
        raise DatasetError(f"{self.source}: {what}. {fix}")

    def validate(self) -> None:
        nf, ns, av, te = self.node_features, self.next_state, self.available, self.terminal
        if nf.ndim != 3 or nf.shape[0] == 0:
            self._fail(f"node_features have shape {nf.shape}, expected (N, S, F) with N > 0", "Fix them.")
        N, S, F = nf.shape
        if F == 0:
            self._fail("the lattices have no node features", "Give at least one feature per node.")
        if len(self.feature_names) != F:
            self._fail(f"{len(self.feature_names)} feature names for {F} features", "Name each feature.")
        if not np.issubdtype(nf.dtype, np.floating) or not np.all(np.isfinite(nf)):
            self._fail("node_features must be finite floats", "Replace NaN/inf before saving.")
        if ns.ndim != 3 or ns.shape[:2] != (N, S) or not np.issubdtype(ns.dtype, np.integer):
            self._fail(
                f"next_state has shape {ns.shape} / dtype {ns.dtype}, expected int (N, S, A)", "Fix it."
            )
        A = ns.shape[2]
        if av.shape != (N, S, A) or av.dtype != bool:
            self._fail(f"available must be bool (N, S, A) = {(N, S, A)}", "Fix it.")
        if te.shape != (N, S) or te.dtype != bool:
            self._fail(f"terminal must be bool (N, S) = {(N, S)}", "Fix it.")
        live = av & ~te[..., None]
        if np.any(live & ((ns < 0) | (ns >= S))):
            i, s, a = np.argwhere(live & ((ns < 0) | (ns >= S)))[0]
            self._fail(f"lattice {i}: next_state[{s}, {a}] = {ns[i, s, a]} is outside 0..{S - 1}", "Fix it.")
        if np.any(~te & ~av.any(-1)):
            i, s = np.argwhere(~te & ~av.any(-1))[0]
            self._fail(f"lattice {i}: node {s} is not terminal but has no available action", "Fix it.")
        if self.true_reward is not None:
            tr = np.asarray(self.true_reward)
            if tr.shape != (N, S) or not np.issubdtype(tr.dtype, np.floating):
                self._fail(
                    f"true_reward must be float (N, S) = {(N, S)}, got {tr.dtype} {tr.shape}", "Fix it."
                )
            if not np.all(np.isfinite(tr)):
                i, s_ = np.argwhere(~np.isfinite(tr))[0]
                self._fail(
                    f"lattice {i}: true_reward is {tr[i, s_]} at node {s_}",
                    "Replace NaN/inf rewards before saving (the same rule as grid datasets).",
                )
        if self.action_names is not None and len(self.action_names) != A:
            self._fail(f"{len(self.action_names)} action names for {A} actions", "Fix it.")
        if len(self.trajectories) == 0:
            self._fail("the dataset holds no decisions", "Add at least one.")
        if self.traj_map.shape != (len(self.trajectories),):
            self._fail("one lattice index per trajectory is needed", "Fix traj_map.")
        if self.actions is not None and len(self.actions) != len(self.trajectories):
            self._fail("one action array per trajectory is needed", "Fix actions.")
        if self.map_group is not None and self.map_group.shape != (N,):
            self._fail(
                f"map_group has {self.map_group.shape[0]} entries for {N} lattices", "Give one per lattice."
            )
        for key, arr in self.extras.items():
            if np.asarray(arr).shape[:1] != (N,):
                self._fail(f"extra {key!r} has shape {np.asarray(arr).shape}, expected (N, ...)", "Fix it.")
        for j, nodes in enumerate(self.trajectories):
            m = int(self.traj_map[j])
            where = f"decision {j}"
            if not 0 <= m < N:
                self._fail(f"{where} names lattice {m}, outside 0..{N - 1}", "Fix its lattice index.")
            nodes = np.asarray(nodes)
            if nodes.ndim != 1 or len(nodes) == 0 or np.any((nodes < 0) | (nodes >= S)):
                self._fail(f"{where}: nodes must be a non-empty sequence in 0..{S - 1}", "Fix them.")
            acts = None if self.actions is None else np.asarray(self.actions[j])
            if acts is not None and len(acts) not in (len(nodes), len(nodes) - 1):
                self._fail(f"{where}: {len(acts)} actions for {len(nodes)} nodes", "Fix them.")
            for k in range(len(nodes)):
                s = int(nodes[k])
                a = None if acts is None or k >= len(acts) else int(acts[k])
                if a is not None and a != -1:
                    if not 0 <= a < A or not av[m, s, a]:
                        self._fail(f"{where} step {k}: action {a} is not available at node {s}", "Fix it.")
                if k + 1 < len(nodes):
                    if te[m, s]:
                        self._fail(
                            f"{where} step {k}: the decision continues after terminal node {s}", "Fix it."
                        )
                    reachable = set(ns[m, s][av[m, s]].tolist())
                    if int(nodes[k + 1]) not in reachable:
                        self._fail(
                            f"{where} step {k}: node {int(nodes[k + 1])} is not reachable from node {s}",
                            "Fix the node sequence.",
                        )
                    if a is not None and a != -1 and int(ns[m, s, a]) != int(nodes[k + 1]):
                        self._fail(
                            f"{where} step {k}: action {a} does not lead to node {int(nodes[k + 1])}",
                            "Fix it.",
                        )

    def subset(self, indices: Sequence[int]) -> LatticeDataset:
        idx = np.asarray([int(i) for i in indices], dtype=np.int64)
        new_index = {int(m): k for k, m in enumerate(idx)}
        keep = [j for j in range(len(self)) if int(self.traj_map[j]) in new_index]
        return LatticeDataset(
            node_features=self.node_features[idx],
            next_state=self.next_state[idx],
            available=self.available[idx],
            terminal=self.terminal[idx],
            feature_names=list(self.feature_names),
            trajectories=[self.trajectories[j] for j in keep],
            traj_map=np.array([new_index[int(self.traj_map[j])] for j in keep], dtype=np.int64),
            actions=None if self.actions is None else [self.actions[j] for j in keep],
            true_reward=None if self.true_reward is None else self.true_reward[idx],
            action_names=self.action_names,
            extras={k: np.asarray(v)[idx] for k, v in self.extras.items()},
            map_group=None if self.map_group is None else self.map_group[idx],
            meta=dict(self.meta),
            source=self.source,
        )

    def split(
        self, fractions: Sequence[float] = (0.7, 0.15, 0.15), seed: int = 0
    ) -> tuple[LatticeDataset, ...]:
        """Split by lattice, shuffled with ``seed``; with ``map_group`` (episodes), by group."""
        return tuple(self.subset(ix) for ix in _group_split(self.n_maps, self.map_group, fractions, seed))

    def mdp(self, indices: Sequence[int] | None = None, device: str | torch.device = "cpu") -> TabularMDP:
        idx = slice(None) if indices is None else np.asarray(indices, dtype=np.int64)
        return TabularMDP(
            torch.from_numpy(self.next_state[idx].astype(np.int64)).to(device),
            available=torch.from_numpy(self.available[idx]).to(device),
            terminal=torch.from_numpy(self.terminal[idx]).to(device),
        )

    def feature_tensor(
        self, indices: Sequence[int] | None = None, device: str | torch.device = "cpu"
    ) -> torch.Tensor:
        """Node features (B, F, S): channel-first like grid features, so reward nets share code."""
        idx = slice(None) if indices is None else np.asarray(indices, dtype=np.int64)
        return (
            torch.from_numpy(self.node_features[idx].astype(np.float32))
            .transpose(1, 2)
            .contiguous()
            .to(device)
        )

    def trajectory_tensor(self, indices: Sequence[int] | None = None, device: str | torch.device = "cpu"):
        idx = list(range(self.n_maps)) if indices is None else [int(i) for i in indices]
        pos = {m: k for k, m in enumerate(idx)}
        states, batch, actions = [], [], []
        for j in range(len(self)):
            m = int(self.traj_map[j])
            if m in pos:
                states.append(np.asarray(self.trajectories[j]).tolist())
                batch.append(pos[m])
                if self.actions is not None:
                    actions.append(np.asarray(self.actions[j]).tolist())
        return Trajectories.from_lists(states, batch, actions if self.actions is not None else None, device)

    def save(self, path: str | os.PathLike) -> None:
        arrays = {
            "format_version": np.array(FORMAT_VERSION),
            "kind": np.array("lattice"),
            "node_features": self.node_features.astype(np.float32),
            "next_state": self.next_state.astype(np.int64),
            "available": self.available,
            "terminal": self.terminal,
            "feature_names": np.array(self.feature_names, dtype=str),
            "traj_map": self.traj_map,
            "traj_offsets": np.cumsum([0] + [len(t) for t in self.trajectories]).astype(np.int64),
            "traj_nodes": np.concatenate([np.asarray(t, dtype=np.int64) for t in self.trajectories]),
            "meta_json": np.array(_json_dumps(self.meta)),
        }
        if self.actions is not None:
            arrays["action_offsets"], arrays["actions"] = _pack(self.actions)
        if self.true_reward is not None:
            arrays["true_reward"] = self.true_reward.astype(np.float32)
        if self.action_names is not None:
            arrays["action_names"] = np.array(self.action_names, dtype=str)
        for k, v in self.extras.items():
            arrays[f"extra_{k}"] = np.asarray(v)
        if self.map_group is not None:
            arrays["map_group"] = self.map_group
        atomic_savez(path, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, max_array_bytes: int | None = None) -> LatticeDataset:
        """Read and validate a lattice dataset: dtype kinds, shapes and offsets, then :meth:`validate`."""
        with Archive(path, max_array_bytes) as a:
            name = a.path
            _check_header(a, "lattice", LATTICE_KEYS, extra_prefix="extra_")
            nf = a.array("node_features", "f", ndim=3, fix="Store node features as float32 (N, S, F).")
            N, S, F = nf.shape
            names = a.strings("feature_names", F)
            ns = a.array("next_state", "iu", ndim=3, fix="Store successor indices as integers (N, S, A).")
            if ns.shape[:2] != (N, S):
                a.fail(f"next_state has shape {ns.shape}, expected ({N}, {S}, A)", "Re-create the file.")
            A = ns.shape[2]
            available = _checked(a, "available", "b", (N, S, A))
            terminal = _checked(a, "terminal", "b", (N, S))
            true_r = _checked(a, "true_reward", "f", (N, S)) if "true_reward" in a else None
            action_names = a.strings("action_names", A) if "action_names" in a else None
            map_group = _checked(a, "map_group", "iu", (N,)) if "map_group" in a else None
            traj_map = a.array("traj_map", "iu", ndim=1, fix="Store lattice indices as integers.")
            nodes = a.array("traj_nodes", "iu", ndim=1, fix="Store node indices as integers.")
            offsets = a.offsets("traj_offsets", "traj_nodes", len(traj_map), len(nodes))
            actions = _load_actions(a, len(traj_map))
            extras = {}
            for k in a.keys:
                if k.startswith("extra_"):
                    arr = a.array(k, "biufUS")
                    if arr.shape[:1] != (N,):
                        a.fail(
                            f"{k!r} has shape {arr.shape}, expected ({N}, ...): one row per lattice",
                            "Fix it.",
                        )
                    extras[k[len("extra_") :]] = arr
            meta = a.json("meta_json") if "meta_json" in a else {}
        return cls(
            node_features=nf,
            next_state=ns,
            available=available,
            terminal=terminal,
            feature_names=names,
            trajectories=_unpack(offsets, nodes),
            traj_map=traj_map,
            actions=actions,
            true_reward=true_r,
            action_names=action_names,
            extras=extras,
            map_group=map_group,
            meta=meta,
            source=name,
        )


def load_dataset(path: str | os.PathLike, max_array_bytes: int | None = None) -> GridDataset | LatticeDataset:
    """Load either kind of dataset, by the file's ``kind``. ``max_array_bytes``: refuse any array
    declared larger than this before reading it (default 4 GiB, :data:`~deep_irl.data.archive.MAX_ARRAY_BYTES`)."""
    with Archive(path, max_array_bytes) as a:
        kind = a.scalar("kind", "US") if "kind" in a else "?"
    if kind == "grid":
        return GridDataset.load(path, max_array_bytes)
    if kind == "lattice":
        return LatticeDataset.load(path, max_array_bytes)
    if kind in KINDS:
        return KINDS[kind].load(path, max_array_bytes)
    raise DatasetError(
        f"{path}: unknown dataset kind {kind!r}. Expected one of {['grid', 'lattice', *KINDS]}."
    )


def _group_split(n: int, groups: np.ndarray | None, fractions: Sequence[float], seed: int) -> list[list[int]]:
    """Indices 0..n-1 split by ``split_indices`` over items, or over groups when given."""
    if groups is None:
        parts = split_indices(n, fractions, seed)
        unit = "maps"
    else:
        names = np.unique(groups)
        parts = [
            np.flatnonzero(np.isin(groups, names[p])).tolist()
            for p in split_indices(len(names), fractions, seed)
        ]
        unit = f"groups ({len(names)} in all)"
    for frac, part in zip(fractions, parts, strict=True):
        if frac > 0 and not part:
            raise DatasetError(
                f"splitting {n} maps by fractions {list(fractions)} leaves a part empty: too few {unit}. "
                "Use more maps or other fractions."
            )
    return parts


def split_indices(n: int, fractions: Sequence[float], seed: int) -> list[list[int]]:
    """Shuffle 0..n-1 with ``seed`` and cut it into parts of the given fractions (each non-empty
    when n allows)."""
    fr = np.asarray(fractions, dtype=np.float64)
    if np.any(fr < 0) or fr.sum() <= 0:
        raise ValueError(f"split fractions must be non-negative and not all zero, got {fractions}")
    perm = np.random.default_rng(seed).permutation(n)
    cuts = np.floor(np.cumsum(fr / fr.sum()) * n + 1e-9).astype(int)
    cuts[-1] = n
    parts, start = [], 0
    for c in cuts:
        parts.append(perm[start:c].tolist())
        start = c
    return parts


# ---------------------------------------------------------------------- helpers
def _pack(seqs: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Variable-length int sequences as (offsets (n + 1,), concatenation)."""
    offsets = np.cumsum([0] + [len(q) for q in seqs]).astype(np.int64)
    return offsets, np.concatenate([np.asarray(q, dtype=np.int64) for q in seqs])


def _unpack(offsets: np.ndarray, flat: np.ndarray) -> list[np.ndarray]:
    return [flat[offsets[j] : offsets[j + 1]] for j in range(len(offsets) - 1)]


def atomic_savez(path: str | os.PathLike, arrays: dict) -> None:
    """np.savez_compressed to a temporary file in the same folder, then an atomic rename."""
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


def _check_header(a: Archive, kind: str, known: set[str], extra_prefix: str | None = None) -> None:
    if "format_version" not in a:
        a.fail("no format_version array; this is not a deep-irl dataset", "Create it with GridDataset.save.")
    version = a.scalar("format_version", "iu")
    if version != FORMAT_VERSION:
        a.fail(
            f"unknown format version {version}; this deep-irl reads version {FORMAT_VERSION}",
            "Upgrade deep-irl or re-create the file.",
        )
    got = a.scalar("kind", "US") if "kind" in a else "?"
    if got != kind:
        a.fail(f"this is a {got!r} dataset, not {kind!r}", "Use load_dataset().")
    unknown = [k for k in a.keys if k not in known and not (extra_prefix and k.startswith(extra_prefix))]
    if unknown:
        import difflib

        hints = [
            f"{k!r} (did you mean {difflib.get_close_matches(k, known, 1)[0]!r}?)"
            if difflib.get_close_matches(k, known, 1)
            else repr(k)
            for k in unknown
        ]
        a.fail(
            f"unknown arrays {', '.join(hints)} in a {kind} dataset",
            f"Use the keys of docs/data.md: {sorted(known)}.",
        )


def _checked(a: Archive, key: str, kinds: str, shape: tuple[int, ...]) -> np.ndarray:
    arr = a.array(key, kinds, ndim=len(shape))
    if arr.shape != shape:
        a.fail(f"{key!r} has shape {arr.shape}, expected {shape}", "Re-create the file.")
    return arr


def _grid_array(a: Archive, key: str, kinds: str, shape: tuple[int, int, int]) -> np.ndarray:
    """A per-cell array of every map, (N, H, W) like ``features``' cells."""
    arr = a.array(key, kinds, ndim=3)
    if arr.shape != shape:
        a.fail(
            f"{key!r} has shape {arr.shape}, expected {shape} like features' (N, H, W)", "Re-create the file."
        )
    return arr


def _load_actions(a: Archive, n: int) -> list[np.ndarray] | None:
    """The optional actions: ``actions`` and ``action_offsets`` come together."""
    if "actions" not in a and "action_offsets" not in a:
        return None
    for key, other in (("actions", "action_offsets"), ("action_offsets", "actions")):
        a.require(key, f" (the file has {other!r}, and one needs the other)")
    acts = a.array("actions", "iu", ndim=1, fix="Store action indices as integers (-1: not recorded).")
    return _unpack(a.offsets("action_offsets", "actions", n, len(acts)), acts)


def _json_dumps(obj) -> str:
    import json

    return json.dumps(obj, sort_keys=True, default=str)
