"""Highway-env's time-to-collision lattices with decisions (file kind ``lattice``).

A :class:`TTCLatticeDataset` holds N lattices (node features (S, F), a deterministic next-state
table (S, A), available actions, terminal nodes) and decisions (lattice index, node sequence,
actions), e.g. from :mod:`deep_irl.envs.demos`. The planner sees them as a
:class:`~deep_irl.mdp.TabularMDP`. (The file kind predates the pose lattice and stays
``lattice`` so that existing files read; :mod:`deep_irl.data.pose_lattice` is the car's.)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from deep_irl.data.archive import Archive
from deep_irl.data.base import Dataset, Selection, index_array, pack, register, write_npz
from deep_irl.mdp import TabularMDP
from deep_irl.planning import Trajectories

LATTICE_KEYS = {
    "format_version", "kind", "node_features", "next_state", "available", "terminal", "feature_names",
    "action_names", "true_reward", "map_group", "traj_map", "traj_offsets", "traj_nodes",
    "action_offsets", "actions", "meta_json",
}  # fmt: skip


@register
@dataclass
class TTCLatticeDataset(Dataset):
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

    kind = "lattice"

    def __post_init__(self) -> None:
        self.traj_map = index_array(self.traj_map, "traj_map", self.source)
        if self.map_group is not None:
            self.map_group = index_array(self.map_group, "map_group", self.source)
        self.validate()

    @property
    def n_maps(self) -> int:
        return self.node_features.shape[0]

    def __len__(self) -> int:
        return len(self.trajectories)

    def __repr__(self) -> str:
        N, S, F = self.node_features.shape
        return f"TTCLatticeDataset({self.source!r}: {N} lattices of {S} nodes, {F} features, {len(self)} decisions)"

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

    def subset(self, indices: Sequence[int]) -> TTCLatticeDataset:
        sel = Selection.of(self.traj_map, indices)
        idx = np.asarray(sel.maps, dtype=np.int64)
        return TTCLatticeDataset(
            node_features=self.node_features[idx],
            next_state=self.next_state[idx],
            available=self.available[idx],
            terminal=self.terminal[idx],
            feature_names=list(self.feature_names),
            trajectories=sel.per_demo(self.trajectories),
            traj_map=sel.traj_map,
            actions=sel.per_demo(self.actions),
            true_reward=None if self.true_reward is None else self.true_reward[idx],
            action_names=self.action_names,
            extras={k: np.asarray(v)[idx] for k, v in self.extras.items()},
            map_group=None if self.map_group is None else self.map_group[idx],
            meta=dict(self.meta),
            source=self.source,
        )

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

    def true_reward_tensor(self, device: str | torch.device = "cpu") -> torch.Tensor | None:
        """The environment's reward on each node (N, S), or None."""
        if self.true_reward is None:
            return None
        return torch.from_numpy(np.asarray(self.true_reward, dtype=np.float32)).to(device)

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
            "node_features": self.node_features.astype(np.float32),
            "next_state": self.next_state.astype(np.int64),
            "available": self.available,
            "terminal": self.terminal,
            "feature_names": np.array(self.feature_names, dtype=str),
            "traj_map": self.traj_map,
            "traj_offsets": pack(self.trajectories)[0],
            "traj_nodes": pack(self.trajectories)[1],
        }
        if self.actions is not None:
            arrays["action_offsets"], arrays["actions"] = pack(self.actions)
        if self.true_reward is not None:
            arrays["true_reward"] = self.true_reward.astype(np.float32)
        if self.action_names is not None:
            arrays["action_names"] = np.array(self.action_names, dtype=str)
        for k, v in self.extras.items():
            arrays[f"extra_{k}"] = np.asarray(v)
        if self.map_group is not None:
            arrays["map_group"] = self.map_group
        write_npz(path, self.kind, self.meta, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, max_array_bytes: int | None = None) -> TTCLatticeDataset:
        """Read and validate a lattice dataset: dtype kinds, shapes and offsets, then :meth:`validate`."""
        with Archive(path, max_array_bytes) as a:
            name = a.path
            a.check_header("lattice", LATTICE_KEYS, extra_prefix="extra_")
            nf = a.array("node_features", "f", ndim=3, fix="Store node features as float32 (N, S, F).")
            N, S, F = nf.shape
            names = a.strings("feature_names", F)
            ns = a.array("next_state", "iu", ndim=3, fix="Store successor indices as integers (N, S, A).")
            if ns.shape[:2] != (N, S):
                a.fail(f"next_state has shape {ns.shape}, expected ({N}, {S}, A)", "Re-create the file.")
            A = ns.shape[2]
            available = a.shaped("available", "b", (N, S, A))
            terminal = a.shaped("terminal", "b", (N, S))
            true_r = a.optional("true_reward", "f", (N, S))
            action_names = a.strings("action_names", A) if "action_names" in a else None
            map_group = a.optional("map_group", "iu", (N,))
            traj_map = a.array("traj_map", "iu", ndim=1, fix="Store lattice indices as integers.")
            nodes = a.array("traj_nodes", "iu", ndim=1, fix="Store node indices as integers.")
            trajectories = a.sequences("traj_offsets", "traj_nodes", len(traj_map), nodes)
            actions = a.actions(len(traj_map))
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
            trajectories=trajectories,
            traj_map=traj_map,
            actions=actions,
            true_reward=true_r,
            action_names=action_names,
            extras=extras,
            map_group=map_group,
            meta=meta,
            source=name,
        )
