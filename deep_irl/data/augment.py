"""Data augmentation by the grid's symmetries: rotations and flips of maps, demonstrations and moves.

A transform g of the dihedral group D4 (4 rotations by 90 degrees, each with or without a
mirror) maps a grid map to another grid map: every (C, H, W) array is rotated / flipped, every
demonstrated cell (r, c) moves to g(r, c), and every action (a move (dr, dc) of the grid's move
set) to the move g(dr, dc). The result is a valid demonstration of the transformed map, and
the MaxEnt model of the transformed map is the transformed model, because

* the 4- and 8-connected move sets are closed under D4, the no-corner-cutting rule is symmetric,
  and slip (a uniformly drawn available action) does not prefer a direction; so the dynamics
  commute with g; and
* the reward network sees transformed features, so the expert's reward, if it is a function of
  the cell's features, transforms with the map.

Features that name a neighbour (BinaryWorld's ``blue_<dr>_<dc>``: the colour of the cell at
offset (dr, dc)) carry a direction: under g the channel of offset o must become the channel of
offset g(o). A dataset declares such channels in ``meta["channel_offsets"]`` (one ``[dr, dc]``
or ``null`` per channel); :func:`transform` then permutes them. Features named
``<name>_<dr>_<dc>`` with signed integer offsets are recognised without the declaration.

When the symmetry does not hold (document it with your data): other directional features (a
slope along +x, a heading, "distance to the north wall"), anisotropic dynamics (a drift, a
conveyor, one-way cells), or a move set that is not symmetric (e.g. a car's motion primitives).
Then only the transforms that leave those unchanged are valid, or none.

``augment(ds, "d4")`` returns a dataset holding every map under every transform (8x the maps,
``map_group`` kept so that a split never separates a map from its copies). Augment the training
split only: held-out maps stay as recorded.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from deep_irl.data.grid import GridDataset


@dataclass(frozen=True)
class Symmetry:
    """``rot`` quarter turns counter-clockwise (np.rot90) after an optional left-right ``flip``."""

    rot: int = 0
    flip: bool = False

    @property
    def name(self) -> str:
        return f"rot{90 * self.rot}" + ("_flip" if self.flip else "")

    def array(self, a: np.ndarray) -> np.ndarray:
        """Transform the last two axes (H, W) of ``a``."""
        if self.flip:
            a = a[..., ::-1]
        return np.ascontiguousarray(np.rot90(a, self.rot, axes=(-2, -1)))

    def shape(self, shape: tuple[int, int]) -> tuple[int, int]:
        H, W = shape
        return (W, H) if self.rot % 2 else (H, W)

    def cells(self, rc: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """(L, 2) (row, col) cells of a map of ``shape`` -> their cells in the transformed map."""
        r, c = rc[:, 0].astype(np.int64), rc[:, 1].astype(np.int64)
        H, W = shape
        if self.flip:
            c = W - 1 - c
        for _ in range(self.rot % 4):  # np.rot90: (r, c) of an (H, W) map -> (W - 1 - c, r)
            r, c, H, W = W - 1 - c, r, W, H
        return np.stack([r, c], 1)

    def move(self, m: tuple[int, int]) -> tuple[int, int]:
        dr, dc = m
        if self.flip:
            dc = -dc
        for _ in range(self.rot % 4):
            dr, dc = -dc, dr
        return (dr, dc)


GROUPS: dict[str, tuple[Symmetry, ...]] = {
    "none": (Symmetry(),),
    "flips": (Symmetry(), Symmetry(0, True), Symmetry(2, False), Symmetry(2, True)),
    "d4": tuple(Symmetry(r, f) for f in (False, True) for r in range(4)),
}


def action_permutation(sym: Symmetry, moves: Sequence[tuple[int, int]]) -> np.ndarray:
    """perm[a] = the action of the transformed grid that moves as g(moves[a])."""
    index = {tuple(m): i for i, m in enumerate(moves)}
    try:
        return np.array([index[sym.move(tuple(m))] for m in moves], dtype=np.int64)
    except KeyError as e:  # cannot happen for the 4/8-connected sets; guards custom move sets
        raise ValueError(f"move set {list(moves)} is not closed under {sym.name}") from e


def channel_offsets(ds: GridDataset) -> list[tuple[int, int] | None]:
    """Per channel, the neighbour offset it describes (``meta["channel_offsets"]`` or names like
    ``blue_-1_+1``), else None (a channel about the cell itself)."""
    declared = ds.meta.get("channel_offsets")
    if declared is not None:
        return [None if o is None else (int(o[0]), int(o[1])) for o in declared]
    out: list[tuple[int, int] | None] = []
    for name in ds.feature_names:
        m = re.fullmatch(r".+_([+-]?\d+)_([+-]?\d+)", name)
        out.append((int(m.group(1)), int(m.group(2))) if m else None)
    return out


def channel_permutation(sym: Symmetry, offsets: Sequence[tuple[int, int] | None], where: str) -> np.ndarray:
    """src[j] = the input channel that becomes output channel j under ``sym``."""
    index = {o: i for i, o in enumerate(offsets) if o is not None}
    src = np.arange(len(offsets))
    for i, o in enumerate(offsets):
        if o is None:
            continue
        target = index.get(sym.move(o))
        if target is None:
            raise ValueError(
                f"{where}: channel {i} describes offset {o}, whose image {sym.move(o)} under {sym.name} has no "
                "channel; add the missing offsets or do not augment this dataset"
            )
        src[target] = i
    return src


def transform(ds: GridDataset, sym: Symmetry) -> GridDataset:
    """``ds`` with every map, demonstration and action transformed by ``sym`` (validated)."""
    perm = action_permutation(sym, ds.moves)
    chans = channel_permutation(sym, channel_offsets(ds), ds.source)
    shapes = [p.shape for p in ds.passable]

    def maps(xs):
        return None if xs is None else [sym.array(x) for x in xs]

    trajectories = [sym.cells(t, shapes[int(m)]) for t, m in zip(ds.trajectories, ds.traj_map, strict=True)]
    actions = None
    if ds.actions is not None:
        acts = [np.asarray(a, dtype=np.int64) for a in ds.actions]
        actions = [np.where(a >= 0, perm[np.clip(a, 0, None)], a) for a in acts]
    return GridDataset(
        features=[sym.array(f)[chans] for f in ds.features],
        passable=maps(ds.passable),
        feature_names=list(ds.feature_names),
        trajectories=trajectories,
        traj_map=ds.traj_map.copy(),
        actions=actions,
        goals=maps(ds.goals),
        true_reward=maps(ds.true_reward),
        cell_size=ds.cell_size.copy(),
        origin=np.zeros_like(ds.origin),  # a rotated map has no place in the world frame
        connectivity=ds.connectivity,
        invalid=ds.invalid,
        slip=ds.slip,
        feature_units=None if ds.feature_units is None else list(ds.feature_units),
        map_group=ds.map_group,
        meta={**ds.meta, "augmented": sym.name},
        source=f"{ds.source} ({sym.name})",
    )


def augment(ds: GridDataset, group: str = "d4") -> GridDataset:
    """Every map of ``ds`` under every transform of ``group`` ("none", "flips", "d4")."""
    if group not in GROUPS:
        raise ValueError(f"augmentation must be one of {sorted(GROUPS)}, got {group!r}")
    syms = GROUPS[group]
    if len(syms) == 1:
        return ds
    parts = [transform(ds, s) for s in syms]
    n = ds.n_maps
    groups = ds.map_group if ds.map_group is not None else np.arange(n)

    def cat(name):
        vals = [getattr(p, name) for p in parts]
        return None if vals[0] is None else [x for v in vals for x in v]

    return GridDataset(
        features=cat("features"),
        passable=cat("passable"),
        feature_names=list(ds.feature_names),
        trajectories=cat("trajectories"),
        traj_map=np.concatenate([p.traj_map + i * n for i, p in enumerate(parts)]),
        actions=cat("actions"),
        goals=cat("goals"),
        true_reward=cat("true_reward"),
        cell_size=np.concatenate([p.cell_size for p in parts]),
        origin=np.concatenate([p.origin for p in parts]),
        connectivity=ds.connectivity,
        invalid=ds.invalid,
        slip=ds.slip,
        feature_units=None if ds.feature_units is None else list(ds.feature_units),
        map_group=np.tile(groups, len(parts)),
        meta={**ds.meta, "augmented": f"{group}: {len(parts)} transforms of each map"},
        source=f"{ds.source} (augmented {group})",
    )
