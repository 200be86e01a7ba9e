"""What every dataset kind shares: the interface, the versioned ``.npz`` conventions, the splits.

Three kinds of demonstrations, one interface (:class:`Dataset`):

* :class:`~deep_irl.data.grid.GridDataset` (file kind ``grid``): grid maps, paths of cells;
* :class:`~deep_irl.data.ttc_lattice.TTCLatticeDataset` (file kind ``lattice``): highway-env's
  time-to-collision lattices (finite MDPs with a next-state table), decisions at the root;
* :class:`~deep_irl.data.pose_lattice.PoseLatticeDataset` (file kind ``lattice_paths``): a car's
  (heading, row, col) pose lattice over grid maps, paths of motion primitives.

Each kind loads and validates its own file (naming the file, the item and the fix) and turns any
subset of its maps into the planner's tensors with one method, :meth:`Dataset.planner_inputs`,
which is all :class:`~deep_irl.data.problem.Problem` needs. The archive checks that the kinds
share (header, per-map feature stacks, actions) live here once. docs/data.md documents the keys.
"""

from __future__ import annotations

import dataclasses
import json
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch

from deep_irl.data.archive import FORMAT_VERSION, Archive, DatasetError
from deep_irl.files import atomic_write
from deep_irl.mdp import GridMDP, StateLatticeMDP, TabularMDP, pad_maps
from deep_irl.planning import PlannerSpec, Trajectories

#: Dataset kinds by their file's ``kind`` (each module registers its class).
KINDS: dict[str, type[Dataset]] = {}


@dataclass
class PlannerInputs:
    """A dataset's maps as planner tensors on one device (what a :class:`Problem` is built from).

    ``cut`` (N,) bool marks demonstrations that stop before their map's goal and ``steps_left``
    (N,) the fewest moves each still had to go: set only for goal-conditioned planning
    (``reach_goal``) of demonstrations cut short; None otherwise."""

    mdp: GridMDP | TabularMDP | StateLatticeMDP
    features: torch.Tensor
    demos: Trajectories
    true_reward: torch.Tensor | None
    cell_size: np.ndarray
    cut: torch.Tensor | None = None
    steps_left: torch.Tensor | None = None


class Dataset(ABC):
    """The interface of the three dataset kinds (module docstring).

    Every kind is a dataclass with ``feature_names``, ``traj_map`` (map of each demonstration),
    ``map_group`` (maps that must stay on one side of a split), ``meta`` and ``source``.
    """

    #: the ``kind`` written into the file
    kind: ClassVar[str]
    #: rewards per (state, action): expert visitations are counted per action
    state_action: ClassVar[bool] = False

    feature_names: list[str]
    traj_map: np.ndarray
    map_group: np.ndarray | None
    meta: dict
    source: str

    # ------------------------------------------------------------------ what each kind provides
    @property
    @abstractmethod
    def n_maps(self) -> int: ...

    @abstractmethod
    def __len__(self) -> int: ...

    @abstractmethod
    def subset(self, map_indices: Sequence[int]) -> Dataset:
        """The maps ``map_indices`` (in that order) and their demonstrations, re-indexed."""

    @abstractmethod
    def mdp(self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"):
        """The planner's MDP of the maps (all by default), padded to one batch."""

    @abstractmethod
    def feature_tensor(
        self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"
    ) -> torch.Tensor:
        """Features (B, C, *map) of the maps, channel first."""

    @abstractmethod
    def trajectory_tensor(
        self, map_indices: Sequence[int] | None = None, device: str | torch.device = "cpu"
    ) -> Trajectories:
        """The demonstrations on the maps as :class:`Trajectories` (map index = position)."""

    @abstractmethod
    def save(self, path: str | os.PathLike) -> None:
        """Write the dataset to ``path`` (.npz) atomically."""

    @classmethod
    @abstractmethod
    def load(cls, path: str | os.PathLike, max_array_bytes: int | None = None) -> Dataset:
        """Read and validate a file written by :meth:`save`."""

    # ------------------------------------------------------------------ shared, overridable
    @property
    def model_kwargs(self) -> dict:
        """What a reward network needs besides the channel count (e.g. a lattice's primitives)."""
        return {}

    def true_reward_tensor(self, device: str | torch.device = "cpu") -> torch.Tensor | None:
        """The hidden true reward of every map (synthetic worlds; for EVD), or None."""
        return None

    def cell_sizes(self) -> np.ndarray:
        """Metres per cell of each map (1 where a map has no metric size)."""
        return np.ones(self.n_maps)

    def planner_inputs(self, planner: PlannerSpec, device: str | torch.device = "cpu") -> PlannerInputs:
        """Every map of this dataset as planner tensors for ``planner``'s semantics (the kinds
        with goals also report demonstrations cut short, for ``reach_goal``)."""
        return PlannerInputs(
            self.mdp(device=device),
            self.feature_tensor(device=device),
            self.trajectory_tensor(device=device),
            self.true_reward_tensor(device),
            self.cell_sizes(),
        )

    def split(self, fractions: Sequence[float] = (0.7, 0.15, 0.15), seed: int = 0) -> tuple:
        """Split *by map* (no map is shared between parts), shuffled with ``seed``; with
        ``map_group``, by group (maps of one group stay on one side)."""
        return tuple(self.subset(ix) for ix in self.split_maps(fractions, seed))

    def split_maps(self, fractions: Sequence[float] = (0.7, 0.15, 0.15), seed: int = 0) -> list[list[int]]:
        """The map indices of each part of :meth:`split` (same fractions and seed, same parts)."""
        return group_split(self.n_maps, self.map_group, fractions, seed)

    def _fail(self, what: str, fix: str, settings: tuple[str, ...] = ()) -> None:
        raise DatasetError(f"{self.source}: {what}. {fix}", settings)

    def _map_subset(self, map_indices: Sequence[int], per_map: tuple[str, ...], per_demo: tuple[str, ...]):
        """The maps ``map_indices`` and their demonstrations, for the grid-map kinds: the maps'
        features, masks, cell sizes, origins and groups, the lists named in ``per_map`` and
        ``per_demo`` (None stays None), the re-numbered ``traj_map`` and a copy of ``meta``."""
        sel = Selection.of(self.traj_map, map_indices)
        idx = sel.maps
        fields = {
            "features": sel.per_map(self.features),
            "passable": sel.per_map(self.passable),
            "cell_size": self.cell_size[idx],
            "origin": self.origin[idx],
            "map_group": None if self.map_group is None else self.map_group[idx],
            "traj_map": sel.traj_map,
            "meta": dict(self.meta),
            **{k: sel.per_map(getattr(self, k)) for k in per_map},
            **{k: sel.per_demo(getattr(self, k)) for k in per_demo},
        }
        return dataclasses.replace(self, **fields)

    def _check_feature_names(self, units: list[str] | None) -> None:
        """At least one channel, each named once, one unit per channel when units are given."""
        C = len(self.feature_names)
        if C == 0:
            self._fail("the dataset has no feature channels", "Give at least one feature channel.")
        if len(set(self.feature_names)) != C:
            self._fail(f"duplicate feature names {self.feature_names}", "Name each channel once.")
        if units is not None and len(units) != C:
            self._fail(f"{len(units)} feature units for {C} channels", "Give one unit per channel.")

    def _check_map(self, i: int, features: np.ndarray, passable: np.ndarray) -> None:
        """Map ``i``'s features (C, H, W) finite floats in ``feature_names`` order and its
        passable mask a bool (H, W) with a passable cell (the kinds with grid maps)."""
        C = len(self.feature_names)
        f, p = features, passable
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


@dataclass
class Selection:
    """Maps ``maps`` of a dataset (in that order) and the demonstrations on them: ``demos`` their
    indices, ``traj_map`` their map indices re-numbered to positions in ``maps``."""

    maps: list[int]
    demos: list[int]
    traj_map: np.ndarray

    @classmethod
    def of(cls, traj_map: np.ndarray, map_indices: Sequence[int]) -> Selection:
        maps = [int(i) for i in map_indices]
        position = {m: k for k, m in enumerate(maps)}
        demos = [j for j, m in enumerate(traj_map.tolist()) if m in position]
        return cls(maps, demos, np.array([position[int(traj_map[j])] for j in demos], dtype=np.int64))

    def per_map(self, xs: list | None) -> list | None:
        """The selected maps' entries of a per-map list (None stays None)."""
        return None if xs is None else [xs[i] for i in self.maps]

    def per_demo(self, xs: list | None) -> list | None:
        """The selected demonstrations' entries of a per-demonstration list (None stays None)."""
        return None if xs is None else [xs[j] for j in self.demos]


@dataclass(kw_only=True)
class MapDataset(Dataset):
    """What the grid-map kinds (grid, pose lattice) hold besides their demonstrations: N maps of
    features (C, H_i, W_i) float32 in ``feature_names`` order and passable masks (H_i, W_i), metres
    per cell ``cell_size`` (N,), the world (x, y) of each map's lower-left corner ``origin``
    (N, 2) (ROS convention: row H - 1, column 0), optional ``feature_units`` and ``map_group``
    (maps that stay on one side of a split), ``meta`` (provenance) and ``source`` (the file)."""

    features: list[np.ndarray]
    passable: list[np.ndarray]
    feature_names: list[str]
    cell_size: np.ndarray | None = None
    origin: np.ndarray | None = None
    feature_units: list[str] | None = None
    map_group: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    source: str = "<memory>"

    @property
    def n_maps(self) -> int:
        return len(self.features)

    def _map_arrays(self, default_cell_size: float) -> None:
        """Normalise the shared arrays (called first in each kind's ``__post_init__``)."""
        n = len(self.features)
        self.traj_map = index_array(self.traj_map, "traj_map", self.source)
        if self.map_group is not None:
            self.map_group = index_array(self.map_group, "map_group", self.source)
        cell = np.full(n, default_cell_size) if self.cell_size is None else self.cell_size
        self.cell_size = np.asarray(cell, dtype=np.float64).reshape(-1)
        origin = np.zeros((n, 2)) if self.origin is None else self.origin
        self.origin = np.asarray(origin, dtype=np.float64).reshape(-1, 2)


def register(cls: type[Dataset]) -> type[Dataset]:
    """Class decorator: files whose ``kind`` is ``cls.kind`` load with ``cls``."""
    KINDS[cls.kind] = cls
    return cls


def load_dataset(path: str | os.PathLike, max_array_bytes: int | None = None) -> Dataset:
    """Load any kind of dataset, by the file's ``kind``. ``max_array_bytes``: refuse any array
    declared larger than this before reading it (default 4 GiB,
    :data:`~deep_irl.data.archive.MAX_ARRAY_BYTES`)."""
    with Archive(path, max_array_bytes) as a:
        kind = a.scalar("kind", "US") if "kind" in a else "?"
    if kind in KINDS:
        return KINDS[kind].load(path, max_array_bytes)
    raise DatasetError(f"{path}: unknown dataset kind {kind!r}. Expected one of {list(KINDS)}.")


# ---------------------------------------------------------------------- splits
def group_split(n: int, groups: np.ndarray | None, fractions: Sequence[float], seed: int) -> list[list[int]]:
    """Indices 0..n-1 split by :func:`split_indices` over items, or over groups when given."""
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


# ---------------------------------------------------------------------- the file format, shared
def index_array(values, what: str, source: str) -> np.ndarray:
    """Map indices as int64, refusing floats and bools (0.99999994 must not become map 0)."""
    a = np.asarray(values)
    if a.size and a.dtype.kind not in "iu":
        raise DatasetError(
            f"{source}: {what} has dtype {a.dtype}, expected integers. Store indices as integers."
        )
    return a.astype(np.int64).reshape(-1)


def pack(seqs: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Variable-length int sequences as (offsets (n + 1,), concatenation)."""
    offsets = np.cumsum([0] + [len(q) for q in seqs]).astype(np.int64)
    return offsets, np.concatenate([np.asarray(q, dtype=np.int64) for q in seqs])


def atomic_savez(path: str | os.PathLike, arrays: dict) -> None:
    """np.savez_compressed to a temporary file in the same folder, then an atomic rename."""
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


def map_arrays(ds: Dataset, features: list[np.ndarray], passable: list[np.ndarray]) -> dict:
    """The arrays of a grid-map file's maps (grid and pose-lattice datasets): names, shapes,
    padded features and passable masks, cell sizes and origins, units and groups when given."""
    arrays = {
        "feature_names": np.array(ds.feature_names, dtype=str),
        "map_shape": np.array([p.shape for p in passable], dtype=np.int64),
        "features": pad_maps([torch.from_numpy(f.astype(np.float32)) for f in features], 0.0).numpy(),
        "passable": pad_maps([torch.from_numpy(p) for p in passable]).numpy(),
        "cell_size": np.asarray(ds.cell_size, dtype=np.float64),
        "origin": np.asarray(ds.origin, dtype=np.float64),
    }
    if getattr(ds, "feature_units", None) is not None:
        arrays["feature_units"] = np.array(ds.feature_units, dtype=str)
    if ds.map_group is not None:
        arrays["map_group"] = ds.map_group
    return arrays


def per_cell(maps: list[np.ndarray] | None, dtype=None) -> np.ndarray | None:
    """Per-map (…, H_i, W_i) arrays padded into one (N, …, H, W) array (False / 0 outside)."""
    if maps is None:
        return None
    t = [torch.from_numpy(np.asarray(m if dtype is None else m.astype(dtype))) for m in maps]
    return pad_maps(t, False if t[0].dtype == torch.bool else 0.0).numpy()


def write_npz(path: str | os.PathLike, kind: str, meta: dict, arrays: dict) -> None:
    """A dataset file: ``arrays`` with the format version, the ``kind`` and ``meta`` (as JSON),
    written atomically."""
    head = {
        "format_version": np.array(FORMAT_VERSION),
        "kind": np.array(kind),
        "meta_json": np.array(json.dumps(meta, sort_keys=True, default=str)),
    }
    atomic_savez(path, {**head, **arrays})
