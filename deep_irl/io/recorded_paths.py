"""Recorded robot paths on a ROS map: CSV files of world coordinates snapped to cells and densified
into valid single moves (:func:`densify_cells`), and :func:`ros_map_dataset`, a validated
:class:`~deep_irl.data.GridDataset` from a map and its recordings. Problems raise
:class:`~deep_irl.io.ros_map.RosMapError` with the file, the item and the fix (docs/nav2.md).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from deep_irl.data.grid import GridDataset
from deep_irl.io.map_features import map_features
from deep_irl.io.ros_map import OCCUPIED, RosMap, RosMapError, load_ros_map, on_map
from deep_irl.mdp.moves import corner_free, merge_corner_turns

TIME_COLUMNS = ("t", "time", "stamp", "timestamp", "sec", "secs")
GOAL_MODES = ("last", "shared", None)


@dataclass
class RecordedPath:
    """A recorded path: ``xy`` (L, 2) metres, optional ``t`` (L,), where each point came from
    (``lines`` (L,): the CSV's line numbers, or a bag's message numbers with ``unit="message"``)."""

    xy: np.ndarray
    t: np.ndarray | None
    lines: np.ndarray
    source: str
    unit: str = "line"


def read_path_csv(path: str | os.PathLike, columns: Sequence[str] | None = None) -> RecordedPath:
    """Read a path of world coordinates from CSV.

    Separators: commas (or, without a comma on the line, whitespace / semicolons). Lines starting
    with ``#`` and blank lines are skipped. With a header (a first row that is not all numbers)
    the columns ``x`` and ``y`` are used, and a time column named one of
    ``t, time, stamp, timestamp, sec, secs`` when present; other columns are ignored. Without a
    header the columns are ``x, y`` or ``x, y, t``; ``columns`` overrides this (e.g.
    ``("t", "x", "y")``). Times, when present, must not decrease.
    """
    name = os.fspath(path)
    if not os.path.isfile(name):
        raise RosMapError(f"{name}: no such path CSV file. Check the path.")
    with open(name, encoding="utf-8", errors="replace") as f:
        raw = f.read().splitlines()
    rows: list[tuple[int, list[str]]] = []
    for i, line in enumerate(raw, start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [p.strip() for p in (s.split(",") if "," in s else s.replace(";", " ").split())]
        rows.append((i, parts))
    if not rows:
        raise RosMapError(f"{name}: the path CSV is empty. Record at least one point as 'x,y' in metres.")

    def is_number(tok: str) -> bool:
        try:
            float(tok)
        except ValueError:
            return False
        return True

    header = None
    if not all(is_number(t) for t in rows[0][1]):
        header = [t.lower() for t in rows[0][1]]
        rows = rows[1:]
        if not rows:
            raise RosMapError(f"{name}: the path CSV has a header but no points. Record at least one point.")
    if columns is not None:
        header = [c.lower() for c in columns]
    if header is None:
        width = len(rows[0][1])
        if width == 2:
            header = ["x", "y"]
        elif width == 3:
            header = ["x", "y", "t"]
        else:
            raise RosMapError(
                f"{name}: line {rows[0][0]} has {width} columns; without a header only 'x,y' or 'x,y,t' "
                "is understood. Add a header naming the x and y columns."
            )
    if "x" not in header or "y" not in header:
        raise RosMapError(
            f"{name}: the header {header} has no 'x' and 'y' columns. Name the metre columns x and y."
        )
    ix, iy = header.index("x"), header.index("y")
    it = next((header.index(c) for c in TIME_COLUMNS if c in header), None)
    xy, ts, lines = [], [], []
    for line_no, parts in rows:
        if len(parts) < len(header):
            raise RosMapError(
                f"{name}: line {line_no} has {len(parts)} columns, the header has {len(header)}. Fix the line."
            )
        try:
            x, y = float(parts[ix]), float(parts[iy])
            t = float(parts[it]) if it is not None else 0.0
        except ValueError as e:
            raise RosMapError(f"{name}: line {line_no}: {e}. Fix the number.") from e
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(t)):
            raise RosMapError(f"{name}: line {line_no} holds a NaN/inf value. Fix or remove the line.")
        xy.append((x, y))
        ts.append(t)
        lines.append(line_no)
    t_arr = np.array(ts) if it is not None else None
    if t_arr is not None and np.any(np.diff(t_arr) < 0):
        k = int(np.argmax(np.diff(t_arr) < 0)) + 1
        raise RosMapError(
            f"{name}: line {lines[k]}: time {t_arr[k]} is earlier than the previous point's "
            f"{t_arr[k - 1]}. Sort the points by time."
        )
    return RecordedPath(np.array(xy, dtype=np.float64), t_arr, np.array(lines, dtype=np.int64), name)


def snap_path(ros_map: RosMap, path: RecordedPath, passable: np.ndarray | None = None) -> np.ndarray:
    """World points -> (L, 2) cells; every point must lie on the map (and on a passable cell when
    ``passable`` is given)."""
    rows, cols = ros_map.world_to_cell(path.xy[:, 0], path.xy[:, 1])
    inside = on_map(rows, cols, ros_map.shape)
    if not inside.all():
        k = int(np.argmin(inside))
        H, W = ros_map.shape
        x0, y0 = ros_map.origin[:2]
        res = ros_map.resolution
        raise RosMapError(
            f"{path.source}: {path.unit} {path.lines[k]}: point ({path.xy[k, 0]:g}, {path.xy[k, 1]:g}) m lies "
            f"outside the map {ros_map.yaml_path} (x in [{x0:g}, {x0 + W * res:g}), "
            f"y in [{y0:g}, {y0 + H * res:g})). Crop the path or use the map it was recorded on."
        )
    cells = np.stack([rows, cols], 1)
    if passable is not None:
        bad = ~passable[rows, cols]
        if bad.any():
            k = int(np.argmax(bad))
            r, c = cells[k]
            raise RosMapError(
                f"{path.source}: {path.unit} {path.lines[k]}: point ({path.xy[k, 0]:g}, {path.xy[k, 1]:g}) m falls "
                f"in impassable cell ({r}, {c}) (occupancy {int(ros_map.occupancy[r, c])}) of "
                f"{ros_map.yaml_path}. The path runs through a wall: fix the recording or the map "
                "(unknown cells become passable with unknown_passable=True)."
            )
    return cells


def line_cells(r0: int, c0: int, r1: int, c1: int) -> list[tuple[int, int, bool]]:
    """The cells the segment between the centres of (r0, c0) and (r1, c1) passes through (an
    integer supercover walk), as (row, col, corner): each step is one orthogonal move, or a
    diagonal move (``corner`` True) where the segment passes exactly through a cell corner."""
    dr, dc = r1 - r0, c1 - c0
    nr, nc = abs(dr), abs(dc)
    sr, sc = (dr > 0) - (dr < 0), (dc > 0) - (dc < 0)
    r, c, ir, ic = r0, c0, 0, 0
    out = [(r, c, False)]
    while ir < nr or ic < nc:
        # The next column boundary is crossed at t = (ic + 1/2) / nc, the next row one at (ir + 1/2) / nr.
        decision = (1 + 2 * ic) * nr - (1 + 2 * ir) * nc
        if decision == 0:
            r, c, ir, ic = r + sr, c + sc, ir + 1, ic + 1
            out.append((r, c, True))
        elif decision < 0:
            c, ic = c + sc, ic + 1
            out.append((r, c, False))
        else:
            r, ir = r + sr, ir + 1
            out.append((r, c, False))
    return out


def densify_cells(
    cells: np.ndarray,
    passable: np.ndarray,
    connectivity: int = 8,
    where: str = "path",
    lines: Sequence[int] | None = None,
    unit: str = "line",
) -> np.ndarray:
    """Consecutive cells -> a path of single valid moves (GridMDP rules).

    Each gap is filled with the cells the straight segment between the two cell centres passes
    through (:func:`line_cells`); every one must be passable, otherwise :class:`RosMapError`
    (the path goes through a wall). Where the segment passes exactly through a corner, the
    diagonal is kept if both orthogonal neighbours are passable, else it goes through the one that
    is (neither: error). With 8-connectivity, two orthogonal steps that turn a corner are then merged
    into one diagonal move when the other corner cell is passable too (no corner cutting) and the
    turning cell is not a recorded one (every recorded cell stays on the path). Consecutive
    duplicates are dropped.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    passable = np.asarray(passable, dtype=bool)
    if len(cells) == 0:
        raise RosMapError(f"{where}: no points. Record at least one point.")

    def fail_at(k: int, msg: str) -> None:
        line = f"{unit} {lines[k]}" if lines is not None else f"point {k}"
        line0 = f"{unit} {lines[k - 1]}" if lines is not None else f"point {k - 1}"
        raise RosMapError(
            f"{where}: the segment from {line0} (cell {tuple(int(v) for v in cells[k - 1])}) to {line} "
            f"(cell {tuple(int(v) for v in cells[k])}) {msg}. The path runs through a wall: fix the "
            "recording (or the map; unknown cells become passable with unknown_passable=True)."
        )

    for k, (r, c) in enumerate(cells):
        if not passable[r, c]:
            line = f"{unit} {lines[k]}" if lines is not None else f"point {k}"
            raise RosMapError(
                f"{where}: {line}: cell ({r}, {c}) is impassable. The path runs through a wall: fix the "
                "recording or the map."
            )
    out: list[tuple[int, int]] = [(int(cells[0, 0]), int(cells[0, 1]))]
    anchors = [True]  # the recorded cells: kept by the diagonal merge
    for k in range(1, len(cells)):
        (r0, c0), (r1, c1) = out[-1], (int(cells[k, 0]), int(cells[k, 1]))
        if (r0, c0) == (r1, c1):
            continue
        walk = line_cells(r0, c0, r1, c1)
        for j in range(1, len(walk)):
            r, c, corner = walk[j]
            pr, pc = walk[j - 1][:2]
            if not passable[r, c]:
                fail_at(k, f"crosses impassable cell ({r}, {c})")
            if corner:
                a, b = passable[pr, c], passable[r, pc]  # the two orthogonal neighbours
                if connectivity == 8 and corner_free(passable, pr, pc, r - pr, c - pc):
                    pass
                elif a:
                    out.append((pr, c))
                    anchors.append(False)
                elif b:
                    out.append((r, pc))
                    anchors.append(False)
                else:
                    fail_at(k, f"squeezes diagonally between impassable cells ({pr}, {c}) and ({r}, {pc})")
            out.append((r, c))
            anchors.append(j == len(walk) - 1)
    path = np.array(out, dtype=np.int64)
    if connectivity == 8:
        path = merge_corner_turns(path, passable, anchors)
    return path


def path_to_cells(
    ros_map: RosMap,
    csv_path: str | os.PathLike,
    passable: np.ndarray | None = None,
    connectivity: int = 8,
    columns: Sequence[str] | None = None,
) -> np.ndarray:
    """Read, snap and densify one CSV path: (L, 2) (row, col) cells in valid single moves."""
    if passable is None:
        passable = ros_map.passable()
    rec = read_path_csv(csv_path, columns)
    cells = snap_path(ros_map, rec, passable)
    return densify_cells(cells, passable, connectivity, where=rec.source, lines=rec.lines)


def ros_map_dataset(
    ros_map: RosMap | str | os.PathLike,
    csv_paths: Sequence[str | os.PathLike],
    goal: str | None = "last",
    unknown_passable: bool = False,
    lethal_threshold: int = OCCUPIED,
    distance_clip: float | None = None,
    extra_layers: Mapping[str, str | os.PathLike] | None = None,
    occupancy_channel: bool = False,
    connectivity: int = 8,
    columns: Sequence[str] | None = None,
) -> GridDataset:
    """A validated :class:`GridDataset` from a ROS map and recorded CSV paths.

    ``goal``: ``"last"`` makes each path's last cell its goal; since goals are per map in a
    GridDataset, each path then gets its own map entry (the arrays are shared in memory, and
    ``meta["map_entries"] = "one per path"``). ``"shared"``: one map whose goal mask is the set of
    all last cells (a path may not pass through another path's goal). ``None``: one map, no goals.
    The other arguments are those of :func:`map_features` and :func:`read_path_csv`.
    (``deep-irl-data``, :mod:`deep_irl.io.recordings`, also reads bags and reports instead of
    refusing what it can cut or leave out.)
    """
    if goal not in GOAL_MODES:
        raise ValueError(f"goal must be one of {GOAL_MODES}, got {goal!r}")
    if not isinstance(ros_map, RosMap):
        ros_map = load_ros_map(ros_map)
    if len(csv_paths) == 0:
        raise RosMapError(f"{ros_map.yaml_path}: no path CSV files given. Pass at least one recorded path.")
    settings = {
        "unknown_passable": unknown_passable,
        "lethal_threshold": lethal_threshold,
        "distance_clip": distance_clip,
        "extra_layers": {k: os.fspath(v) for k, v in (extra_layers or {}).items()},
        "occupancy_channel": occupancy_channel,
    }
    maps = map_features(ros_map, **settings)
    passable = maps[1]
    trajs = [path_to_cells(ros_map, p, passable, connectivity, columns) for p in csv_paths]
    sources = [os.fspath(p) for p in csv_paths]
    for src, cells in zip(sources, trajs, strict=True):
        k = goal_revisit(cells)
        if goal is not None and k is not None:
            raise RosMapError(
                f"{src}: the path visits its last cell {tuple(int(v) for v in cells[-1])} already at step {k}; as "
                "the goal it may only be reached at the end. Trim the recording or build the dataset with goal=None."
            )
    return assemble_grid_dataset(ros_map, maps, settings, trajs, sources, goal, connectivity)


def goal_revisit(cells: np.ndarray) -> int | None:
    """The first step at which a path is at its last cell before its end (None: it is not)."""
    last = tuple(int(v) for v in cells[-1])
    seen = [k for k in range(len(cells) - 1) if tuple(int(v) for v in cells[k]) == last]
    return seen[0] if seen else None


def assemble_grid_dataset(
    ros_map: RosMap,
    maps: tuple[np.ndarray, np.ndarray, list[str], list[str]],
    settings: Mapping,
    trajs: Sequence[np.ndarray],
    sources: Sequence[str],
    goal: str | None,
    connectivity: int = 8,
    meta_extra: Mapping | None = None,
) -> GridDataset:
    """The :class:`GridDataset` of cell paths ``trajs`` on ``ros_map`` (``maps``: what
    :func:`map_features` returned with ``settings``), with the goals ``goal`` says
    (:func:`ros_map_dataset`) and the map's provenance in ``meta``."""
    features, passable, names, units = maps
    goals = None
    if goal == "last":
        n_maps = len(trajs)
        traj_map = np.arange(n_maps)
        goals = []
        for cells in trajs:
            g = np.zeros_like(passable)
            g[cells[-1, 0], cells[-1, 1]] = True
            goals.append(g)
    else:
        n_maps = 1
        traj_map = np.zeros(len(trajs), dtype=np.int64)
        if goal == "shared":
            g = np.zeros_like(passable)
            for cells in trajs:
                g[cells[-1, 0], cells[-1, 1]] = True
            for src, cells in zip(sources, trajs, strict=True):
                hit = [k for k in range(len(cells) - 1) if g[cells[k, 0], cells[k, 1]]]
                if hit:
                    raise RosMapError(
                        f"{src}: step {hit[0]} passes through cell {tuple(int(v) for v in cells[hit[0]])}, the goal of another "
                        "path. With goal='shared' no path may cross another's goal: use goal='last'."
                    )
            goals = [g]
    meta = {
        **ros_map.provenance(),
        **settings,
        "paths": list(sources),
        "goal": goal,
        "map_entries": "one per path" if goal == "last" else "one",
        **dict(meta_extra or {}),
    }
    return GridDataset(
        features=[features] * n_maps,
        passable=[passable] * n_maps,
        feature_names=names,
        trajectories=trajs,
        traj_map=traj_map,
        goals=goals,
        cell_size=np.full(n_maps, ros_map.resolution),
        origin=np.tile(ros_map.origin_xy, (n_maps, 1)),
        connectivity=connectivity,
        feature_units=units,
        meta=meta,
        source=ros_map.yaml_path,
    )
