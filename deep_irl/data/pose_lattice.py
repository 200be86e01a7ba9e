"""Pose-lattice datasets (file kind ``lattice_paths``): a car's demonstrations on grid maps.

A :class:`PoseLatticeDataset` holds N maps (cell features (C, H, W), passable, goal cells or goal
poses, optionally the hidden true cell cost and true primitive penalties) and the primitive set
(the file's JSON and its SHA-256 travel inside the dataset). A demonstration is a sequence of
poses with the primitive taken at each: (L, 4) int rows (heading, row, col, action), the last
action -1. Loading validates every step: a step must be an *available* primitive from the previous
pose (all its swept cells on the map and passable) that leads to the next pose, and no pose may be
a dead end (docs/car_lattice.md). Same versioned ``.npz`` conventions as :mod:`deep_irl.data.base`.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from deep_irl.data.archive import Archive, DatasetError
from deep_irl.data.base import (
    MapDataset,
    map_arrays,
    pack,
    per_cell,
    register,
    write_npz,
)
from deep_irl.data.grid import GridDataset
from deep_irl.mdp import MOVES_8, StateLatticeMDP, pad_maps
from deep_irl.mdp.moves import merge_corner_turns, steps_valid
from deep_irl.mdp.primitives import FEATURE_NAMES, PrimitiveError, PrimitiveSet, parse_primitives, wrap_angle
from deep_irl.planning import Trajectories

KIND = "lattice_paths"
PATH_KEYS = {
    "format_version", "kind", "feature_names", "feature_units", "map_shape", "features", "passable",
    "primitives_json", "primitives_sha256", "cell_size", "origin", "stay", "traj_map", "traj_offsets",
    "traj_steps", "meta_json", "goal_cells", "goal_poses", "true_cell_cost", "true_weights", "map_group",
}  # fmt: skip


@register
@dataclass(kw_only=True)
class PoseLatticeDataset(MapDataset):
    """Grid maps with car-like (pose, primitive) demonstrations.

    Attributes:
        features: N float32 (C, H_i, W_i); passable: N bool (H_i, W_i); feature_names (C,).
        primitives: the :class:`~deep_irl.mdp.primitives.PrimitiveSet` the car drives.
        paths: int (L, 4) rows (heading, row, col, action); the last action is -1.
        traj_map: (n,) map of each path.
        goal_cells: optional N bool (H_i, W_i): terminal cells, any heading.
        goal_poses: optional N bool (K, H_i, W_i): terminal poses.
        true_cell_cost: optional N float (H_i, W_i); true_weights: optional (F,) true primitive
            penalties (the car world's; for evaluation).
        cell_size (N,) metres per cell (the primitives' grid resolution); origin (N, 2).
        stay: the MDP has the *stay* action.
    """

    primitives: PrimitiveSet
    paths: list[np.ndarray]
    traj_map: np.ndarray
    goal_cells: list[np.ndarray] | None = None
    goal_poses: list[np.ndarray] | None = None
    true_cell_cost: list[np.ndarray] | None = None
    true_weights: np.ndarray | None = None
    stay: bool = False

    kind = KIND
    state_action = True  # the lattice reward is per (pose, primitive): expert visitations per action

    def __post_init__(self) -> None:
        self._map_arrays(default_cell_size=self.primitives.grid_resolution)
        if self.true_weights is not None:
            self.true_weights = np.asarray(self.true_weights, dtype=np.float64)
        self.validate()

    # ------------------------------------------------------------------ facts
    def __len__(self) -> int:
        return len(self.paths)

    def __repr__(self) -> str:
        return (
            f"PoseLatticeDataset({self.source!r}: {self.n_maps} maps, {len(self)} paths, "
            f"{self.primitives.n_headings} headings, {len(self.primitives)} primitives)"
        )

    def cell_sizes(self) -> np.ndarray:
        return np.asarray(self.cell_size, dtype=np.float64)

    @property
    def model_kwargs(self) -> dict:
        """What a lattice reward needs besides the channel count (the app passes it on)."""
        return {"primitives": self.primitives, "stay": self.stay}

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        n = self.n_maps
        K = self.primitives.n_headings
        if n == 0:
            self._fail("the dataset holds no maps", "Add at least one map.")
        if not self.paths:
            self._fail("the dataset holds no paths", "Add at least one demonstration.")
        if len(self.passable) != n:
            self._fail(f"{len(self.passable)} passable masks for {n} maps", "Give one mask per map.")
        if self.cell_size.shape != (n,) or not np.allclose(self.cell_size, self.primitives.grid_resolution):
            self._fail(
                f"cell_size {self.cell_size.tolist()[:3]}... differs from the primitives' grid_resolution "
                f"{self.primitives.grid_resolution}",
                "Use primitives generated for the maps' resolution.",
            )
        if self.origin.shape != (n, 2):
            self._fail("origin must be (N, 2) metres", "Give each map's lower-left corner.")
        self._check_feature_names(self.feature_units)
        for i in range(n):
            p = self.passable[i]
            self._check_map(i, self.features[i], p)
            for name, arrs, shape in (
                ("goal_cells", self.goal_cells, p.shape),
                ("goal_poses", self.goal_poses, (K, *p.shape)),
                ("true_cell_cost", self.true_cell_cost, p.shape),
            ):
                if arrs is None:
                    continue
                if len(arrs) != n or arrs[i].shape != shape:
                    self._fail(f"map {i}: {name} must have shape {shape}", f"Give one {name} array per map.")
            if self.true_cell_cost is not None and (
                not np.all(np.isfinite(self.true_cell_cost[i][p])) or np.any(self.true_cell_cost[i][p] < 0)
            ):
                self._fail(f"map {i}: true_cell_cost must be finite and >= 0 on passable cells", "Fix it.")
        if self.true_weights is not None and self.true_weights.shape != (len(FEATURE_NAMES),):
            self._fail(f"true_weights must hold {len(FEATURE_NAMES)} values {FEATURE_NAMES}", "Fix it.")
        if self.traj_map.shape != (len(self.paths),):
            self._fail("one map index per path is needed", "Fix traj_map.")
        mdp = self.mdp()
        for b in mdp.dead_end_maps():
            self._fail(
                f"map {b}: {mdp.dead_end_reason(b)}",
                "Use primitives with a smaller turning radius (or reversing ones), a map with more room, or "
                "leave the map out.",
            )
        K_, Hp, Wp = mdp.state_shape
        avail = mdp.available.cpu().numpy()
        state = mdp.state_mask.cpu().numpy()
        term = mdp.terminal.cpu().numpy()
        kk, dr, dc = (t.cpu().numpy() for t in mdp.action_targets())
        A = mdp.n_actions
        for j, path in enumerate(self.paths):
            m = int(self.traj_map[j])
            where = f"path {j}"
            if not 0 <= m < n:
                self._fail(f"{where} names map {m}, outside 0..{n - 1}", "Fix its map index.")
            if not isinstance(path, np.ndarray) or path.ndim != 2 or path.shape[1] != 4 or not len(path):
                self._fail(
                    f"{where}: steps must be a non-empty (L, 4) array (heading, row, col, action)", "Fix it."
                )
            if not np.issubdtype(path.dtype, np.integer):
                self._fail(f"{where}: steps have dtype {path.dtype}", "Store them as integers.")
            H, W = self.passable[m].shape
            for s, (k, r, c, a) in enumerate(path.tolist()):
                at = f"{where} step {s}: pose (heading {k}, row {r}, col {c})"
                if not (0 <= k < K and 0 <= r < H and 0 <= c < W):
                    self._fail(
                        f"{at} is off map {m} ({K} headings, {H} x {W})", "Snap the path to the lattice."
                    )
                if not self.passable[m][r, c]:
                    self._fail(f"{at} is on an impassable cell of map {m}", "Fix the path.")
                if not state[m, k, r, c]:
                    self._fail(
                        f"{at} is a dead end: no primitive sequence drives on from it", "Fix the path."
                    )
                last = s == len(path) - 1
                if term[m, k, r, c] and not last:
                    self._fail(f"{at} reaches a goal but the path goes on", "End paths at their goal.")
                if last:
                    if a != -1:
                        self._fail(f"{at}: the last step's action is {a}", "Give -1 for the last pose.")
                    continue
                if not 0 <= a < A or not avail[m, a, k, r, c]:
                    self._fail(
                        f"{at}: action {a} is not an available primitive there (a swept cell is off the map "
                        "or impassable, or it leads to a dead end)",
                        "Snap the path to primitives the map allows.",
                    )
                nxt = (int(kk[k, a]), r + int(dr[k, a]), c + int(dc[k, a]))
                if tuple(path[s + 1, :3].tolist()) != nxt:
                    self._fail(
                        f"{at}: action {a} leads to {nxt}, not to the next pose {tuple(path[s + 1, :3].tolist())}",
                        "Fix the action or the poses.",
                    )
        del K_, Hp, Wp

    # ------------------------------------------------------------------ subsets
    def subset(self, map_indices: Sequence[int]) -> PoseLatticeDataset:
        """The maps ``map_indices`` (in that order) and their paths, re-indexed."""
        return self._map_subset(map_indices, ("goal_cells", "goal_poses", "true_cell_cost"), ("paths",))

    def with_primitives(self, primitives: PrimitiveSet) -> PoseLatticeDataset:
        """The same maps and paths driven with another primitive file (e.g. one with more
        primitives for planning): each step's primitive is matched in ``primitives`` by its start
        and end heading, end cell and direction (the same swept cells preferred), and the paths
        are validated again (their swept cells under the new file must be free). A step with no
        such primitive raises :class:`DatasetError` naming the path, the step and the fix
        (setting ``primitives``)."""
        old = self.primitives
        fix = (
            "Train with the dataset's own primitives (primitives=null), or rebuild the dataset from the recordings "
            "with this file (deep-irl-data primitives=FILE)."
        )
        if old.n_headings != primitives.n_headings or not np.allclose(
            wrap_angle(old.heading_angles - primitives.heading_angles), 0.0, atol=1e-6
        ):
            raise DatasetError(
                f"{self.source}: primitives {primitives.source} have {primitives.n_headings} headings "
                f"{np.round(primitives.heading_angles, 4).tolist()}, the dataset's paths {old.n_headings} "
                f"{np.round(old.heading_angles, 4).tolist()}. {fix}",
                ("primitives",),
            )
        if abs(old.grid_resolution - primitives.grid_resolution) > 1e-9:
            raise DatasetError(
                f"{self.source}: primitives {primitives.source} are for {primitives.grid_resolution:g} m cells, "
                f"the dataset's maps have {old.grid_resolution:g} m. {fix}",
                ("primitives",),
            )
        match = np.full(len(old), -1, dtype=np.int64)
        for p in range(len(old)):
            same = [
                q
                for q in range(len(primitives))
                if primitives.start[q] == old.start[p]
                and primitives.end[q] == old.end[p]
                and primitives.reverse[q] == old.reverse[p]
                and np.array_equal(primitives.end_offset[q], old.end_offset[p])
            ]
            swept = {tuple(v) for v in old.swept[p].tolist()}
            exact = [q for q in same if {tuple(v) for v in primitives.swept[q].tolist()} == swept]
            if exact or same:
                match[p] = (exact or same)[0]
        paths = []
        for j, path in enumerate(self.paths):
            new = path.copy()
            for s, (k, _, _, a) in enumerate(path[:-1].tolist()):
                p = int(old.table[k, a]) if a < old.table.shape[1] else -1
                if p < 0:
                    continue  # stay
                if match[p] < 0:
                    dr, dc = (int(v) for v in old.end_offset[p])
                    raise DatasetError(
                        f"{self.source}: path {j} step {s} drives primitive {p} (heading {k} -> {int(old.end[p])}, "
                        f"to the cell {dr:+d} rows, {dc:+d} cols{', reversing' if old.reverse[p] else ''}), which "
                        f"{primitives.source} does not have. {fix}",
                        ("primitives",),
                    )
                new[s, 3] = primitives.action[match[p]]
            paths.append(new)
        try:
            return dataclasses.replace(self, primitives=primitives, paths=paths)
        except DatasetError as e:
            raise DatasetError(
                f"{e} (with the primitives {primitives.source}) {fix}", ("primitives",)
            ) from None

    # ------------------------------------------------------------------ planner tensors
    def mdp(
        self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"
    ) -> StateLatticeMDP:
        """A padded :class:`StateLatticeMDP` of the maps (all by default)."""
        idx = range(self.n_maps) if map_indices is None else [int(i) for i in map_indices]
        passable = pad_maps([torch.from_numpy(self.passable[i]) for i in idx]).to(device)
        gc = gp = None
        if self.goal_cells is not None:
            gc = pad_maps([torch.from_numpy(self.goal_cells[i]) for i in idx]).to(device)
        if self.goal_poses is not None:
            gp = pad_maps([torch.from_numpy(self.goal_poses[i]) for i in idx]).to(device)
        return StateLatticeMDP(passable, self.primitives, goals=gp, goal_cells=gc, stay=self.stay)

    def feature_tensor(self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"):
        idx = range(self.n_maps) if map_indices is None else [int(i) for i in map_indices]
        return pad_maps([torch.from_numpy(self.features[i].astype(np.float32)) for i in idx], value=0.0).to(
            device
        )

    def trajectory_tensor(self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"):
        """Paths as :class:`Trajectories`: flat poses (k * H + r) * W + c of the padded batch, actions."""
        idx = list(range(self.n_maps)) if map_indices is None else [int(i) for i in map_indices]
        pos = {m: k for k, m in enumerate(idx)}
        H = max(self.passable[i].shape[0] for i in idx)
        W = max(self.passable[i].shape[1] for i in idx)
        states, batch, actions = [], [], []
        for j, path in enumerate(self.paths):
            m = int(self.traj_map[j])
            if m in pos:
                states.append(((path[:, 0] * H + path[:, 1]) * W + path[:, 2]).tolist())
                actions.append(path[:, 3].tolist())
                batch.append(pos[m])
        if not states:
            raise DatasetError(f"{self.source}: no paths on maps {idx}")
        return Trajectories.from_lists(states, batch, actions, device)

    # ------------------------------------------------------------------ disk
    def save(self, path: str | os.PathLike) -> None:
        """Write the dataset to ``path`` (.npz) atomically."""
        arrays = {
            **map_arrays(self, self.features, self.passable),
            "primitives_json": np.array(self.primitives.dumps()),
            "primitives_sha256": np.array(self.primitives.sha256),
            "stay": np.array(self.stay),
            "traj_map": self.traj_map,
            "traj_offsets": pack(self.paths)[0],
            "traj_steps": np.concatenate(self.paths).astype(np.int64),
        }
        for name in ("goal_cells", "goal_poses", "true_cell_cost"):
            arr = per_cell(getattr(self, name))
            if arr is not None:
                arrays[name] = arr
        if self.true_weights is not None:
            arrays["true_weights"] = self.true_weights
        write_npz(path, KIND, self.meta, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, max_array_bytes: int | None = None) -> PoseLatticeDataset:
        """Read and validate a dataset written by :meth:`save`: every array's dtype kind, shape and
        range (before its data is read where the header tells), the embedded primitive file, then
        every step (:meth:`validate`)."""
        with Archive(path, max_array_bytes) as a:
            name = a.path
            a.check_header(KIND, PATH_KEYS)
            maps = a.map_stack()
            fields = maps.fields()
            a.require("primitives_json", " (the motion primitives the paths are made of)")
            text = a.scalar("primitives_json", "US")
            try:
                prims = parse_primitives(json.loads(text), f"{name} (primitives_json)")
            except (PrimitiveError, json.JSONDecodeError) as e:
                raise DatasetError(
                    f"{name}: the embedded primitive file is invalid: {e}. Re-create the dataset."
                ) from e
            if "primitives_sha256" in a:
                prims.sha256 = str(a.scalar("primitives_sha256", "US"))
            K = int(prims.n_headings)
            goal_cells = maps.grid("goal_cells", "b", optional=True)
            goal_poses = a.optional("goal_poses", "b", (maps.n, K, *maps.padded_shape))
            true_cost = maps.grid("true_cell_cost", "f", optional=True)
            true_w = a.array("true_weights", "f", ndim=1) if "true_weights" in a else None
            stay = bool(a.scalar("stay", "b")) if "stay" in a else False
            traj_map = a.array("traj_map", "iu", ndim=1, fix="Store map indices as integers.")
            steps = a.array(
                "traj_steps", "iu", ndim=2, fix="Store steps as integer (heading, row, col, action)."
            )
            if steps.shape[1:] != (4,):
                a.fail(
                    f"traj_steps has shape {steps.shape}, expected (total, 4) (heading, row, col, action)",
                    "Re-create the file.",
                )
            paths = a.sequences("traj_offsets", "traj_steps", len(traj_map), steps)
        per_map = maps.per_map
        return cls(
            **fields,
            primitives=prims,
            paths=paths,
            traj_map=traj_map,
            goal_cells=per_map(goal_cells),
            goal_poses=per_map(goal_poses),
            true_cell_cost=per_map(true_cost),
            true_weights=true_w,
            stay=stay,
        )

    # ------------------------------------------------------------------ the grid baseline's view
    def to_grid(self, drop_unprojectable: bool = False):
        """The same maps and paths as a :class:`~deep_irl.data.GridDataset`: each path projected to
        the cells it passes through, as 8-connected moves without corner cutting
        (:meth:`swept_cells`). Goals become goal cells. A path of available primitives always
        projects (a corner its path crosses is swept, so both of the corner's cells are free);
        one that does not raises :class:`DatasetError` (or, with ``drop_unprojectable``, is left
        out and counted in ``meta``)."""
        cells_out, kept = [], []
        H_W = [p.shape for p in self.passable]
        for j, path in enumerate(self.paths):
            m = int(self.traj_map[j])
            try:
                cells_out.append(self.swept_cells(path, m, where=f"path {j}"))
                kept.append(j)
            except DatasetError:
                if not drop_unprojectable:
                    raise
        goals = None
        if self.goal_cells is not None or self.goal_poses is not None:
            goals = []
            for i, hw in enumerate(H_W):
                g = np.zeros(hw, dtype=bool)
                if self.goal_cells is not None:
                    g |= self.goal_cells[i]
                if self.goal_poses is not None:
                    g |= self.goal_poses[i].any(0)
                goals.append(g)
        move = {mv: a for a, mv in enumerate(MOVES_8)}
        return GridDataset(
            features=[f.copy() for f in self.features],
            passable=[p.copy() for p in self.passable],
            feature_names=list(self.feature_names),
            trajectories=cells_out,
            traj_map=self.traj_map[kept],
            actions=[
                np.array([move[tuple(d)] for d in np.diff(c, axis=0).tolist()], dtype=np.int64)
                for c in cells_out
            ],
            goals=goals,
            true_reward=None
            if self.true_cell_cost is None
            else [
                np.where(p, -c, 0.0).astype(np.float32)
                for p, c in zip(self.passable, self.true_cell_cost, strict=True)
            ],
            cell_size=self.cell_size.copy(),
            origin=self.origin.copy(),
            connectivity=8,
            feature_units=self.feature_units,
            map_group=self.map_group,
            meta={
                **self.meta,
                "projected_from": KIND,
                "primitives_sha256": self.primitives.sha256,
                "dropped_paths": len(self.paths) - len(kept),
                "kept_paths": kept,
            },
            source=f"{self.source} (projected to cells)",
        )

    def swept_cells(self, path: np.ndarray, m: int, where: str = "path") -> np.ndarray:
        """A lattice path as a grid path (L', 2): the cells its primitives' paths pass through
        (their traces, :func:`deep_irl.mdp.primitives.trace_cells`, all swept cells), in order,
        with orthogonal corner turns merged into diagonals where the grid allows them
        (:func:`deep_irl.mdp.moves.merge_corner_turns`); every pose's cell stays on it."""
        passable = self.passable[m]
        out = [tuple(path[0, 1:3].tolist())]
        anchors = [True]
        for k, r, c, a in path[:-1].tolist():
            p = int(self.primitives.table[k, a]) if a < self.primitives.table.shape[1] else -1
            if p < 0:
                continue  # stay
            trace = self.primitives.trace[p]
            for n, (dr, dc) in enumerate(trace.tolist()):
                cell = (r + dr, c + dc)
                if cell != out[-1]:
                    out.append(cell)
                    anchors.append(n == len(trace) - 1)
        cells = np.array(out, dtype=np.int64)
        H, W = passable.shape
        ok = (cells[:, 0] >= 0) & (cells[:, 0] < H) & (cells[:, 1] >= 0) & (cells[:, 1] < W)
        ok[ok] = passable[cells[ok, 0], cells[ok, 1]]
        if ok.all():
            ok[1:] = steps_valid(passable, cells[:-1], cells[1:])
        if not ok.all():
            raise DatasetError(
                f"{self.source}: {where} leaves the passable cells of map {m} (or cuts a corner) at cell "
                f"{tuple(cells[int(np.argmin(ok))].tolist())}: not a path of available primitives. "
                "Snap the path to primitives the map allows."
            )
        return merge_corner_turns(cells, passable, anchors)
