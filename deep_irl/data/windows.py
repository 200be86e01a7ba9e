"""Windows around demonstrations: train on crops of large maps instead of the whole maps.

A robot's map has 10^5 - 10^6 cells and a demonstration crosses a small part of it. Each
demonstration gets its own window, its bounding box grown by ``margin`` cells on every side
(clipped to the map), holding the cropped features, passable cells, goals and true reward; the
path is shifted into it. Windows of different sizes share a batch by padding (impassable), as
maps of different sizes always have.

What it approximates: the MaxEnt model of a window is the model of the whole map with every
path that leaves the window removed (the window's border is a wall). The demonstration itself
stays inside, so its likelihood only loses the probability of detours wider than the margin; the
expected visitations lose the mass that would have left. With a margin larger than the
demonstrations' detours the gradient is nearly the full map's (docs/planner.md measures it).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from deep_irl.data.archive import DatasetError
from deep_irl.data.grid import GridDataset


def window_bounds(cells: np.ndarray, margin: int, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1), inclusive, of a path's bounding box grown by ``margin`` (clipped)."""
    H, W = shape
    r0, c0 = np.asarray(cells).min(0) - margin
    r1, c1 = np.asarray(cells).max(0) + margin
    return max(int(r0), 0), min(int(r1), H - 1), max(int(c0), 0), min(int(c1), W - 1)


def demonstration_windows(ds: GridDataset, margin: int) -> GridDataset:
    """One window per demonstration (module docstring): a :class:`GridDataset` whose map k is
    demonstration k's window; ``meta["windows"]`` records each window's source map and bounds."""
    if not isinstance(ds, GridDataset):
        raise DatasetError(
            f"{ds.source}: windows={margin} crops grid maps; {type(ds).__name__} is not one. Use windows=null.",
            ("windows",),
        )
    if int(margin) < 0:
        raise DatasetError(f"windows={margin}: the margin must be >= 0 cells", ("windows",))
    margin = int(margin)
    feats, passable, goals, true_r, origin, cell, group, trajs, bounds = [], [], [], [], [], [], [], [], []
    for j, cells in enumerate(ds.trajectories):
        m = int(ds.traj_map[j])
        H, W = ds.passable[m].shape
        r0, r1, c0, c1 = window_bounds(cells, margin, (H, W))
        rows, cols = slice(r0, r1 + 1), slice(c0, c1 + 1)
        feats.append(np.ascontiguousarray(ds.features[m][:, rows, cols]))
        passable.append(np.ascontiguousarray(ds.passable[m][rows, cols]))
        if ds.goals is not None:
            goals.append(np.ascontiguousarray(ds.goals[m][rows, cols]))
        if ds.true_reward is not None:
            true_r.append(np.ascontiguousarray(ds.true_reward[m][rows, cols]))
        res = float(ds.cell_size[m])
        ox, oy = ds.origin[m]
        origin.append((ox + c0 * res, oy + (H - 1 - r1) * res))  # the window's lower-left corner
        cell.append(res)
        group.append(int(ds.map_group[m]) if ds.map_group is not None else m)
        trajs.append(np.asarray(cells) - np.array([r0, c0]))
        bounds.append([m, r0, r1, c0, c1])
    meta = {**ds.meta, "windows": {"margin": margin, "map_r0_r1_c0_c1": bounds}}
    return dataclasses.replace(
        ds,
        features=feats,
        passable=passable,
        trajectories=trajs,
        traj_map=np.arange(len(trajs), dtype=np.int64),
        goals=goals if ds.goals is not None else None,
        true_reward=true_r if ds.true_reward is not None else None,
        cell_size=np.asarray(cell),
        origin=np.asarray(origin, dtype=np.float64),
        map_group=np.asarray(group, dtype=np.int64),
        meta=meta,
        source=f"{ds.source} (windows of margin {margin})",
    )
