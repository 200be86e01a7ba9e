"""Plan a least-cost path on a cost map and draw it.

Usage::

    python scripts/plan_on_costmap.py COSTMAP (.npy or .yaml) --start R C --goal R C [--out plan.png]
    python scripts/plan_on_costmap.py costmap.yaml --world --start X Y --goal X Y --expert run1.csv

Start and goal are (row, col) cells, or world (x, y) metres with ``--world`` (the cost map's
resolution and origin convert them; a bare .npy has resolution 1 and origin (0, 0) unless a
.yaml of the same stem lies beside it). The planner is :func:`deep_irl.export.costmap.plan_on_costmap`
(Dijkstra, 8-connected by default, no corner cutting; path cost = sum of visited cells' costs,
start and goal included). ``--expert`` overlays a recorded path: a CSV of world (x, y) metres
(see docs/nav2.md) or a .npy (L, 2) of (row, col) cells. Prints the path's length and cost;
exits with status 3 when the goal is unreachable (1: bad input, 2: bad arguments). docs/nav2.md has the details.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from deep_irl.export.costmap import costmap_path_cost, load_costmap, path_length, plan_on_costmap
from deep_irl.io.recorded_paths import densify_cells, read_path_csv
from deep_irl.io.ros_map import RosMapError, load_ros_map


def load_expert(path: str, costmap) -> np.ndarray:
    """An expert path as (L, 2) cells: a .npy of cells, or a CSV of world (x, y) metres snapped to the
    cost map (and densified into single moves where the path stays on passable cells)."""
    if path.endswith(".npy"):
        cells = np.load(path, allow_pickle=False)
        if cells.ndim != 2 or cells.shape[1] != 2:
            raise RosMapError(f"{path}: an expert .npy must be (L, 2) (row, col) cells, got {cells.shape}.")
        return cells.astype(np.int64)
    rec = read_path_csv(path)
    rows, cols = costmap.world_to_cell(rec.xy[:, 0], rec.xy[:, 1])
    H, W = costmap.shape
    off = (rows < 0) | (rows >= H) | (cols < 0) | (cols >= W)
    if off.any():
        k = int(np.argmax(off))
        raise RosMapError(
            f"{path}: line {rec.lines[k]}: point ({rec.xy[k, 0]:g}, {rec.xy[k, 1]:g}) m is off the cost map "
            f"{costmap.source}. Use the cost map of the map the path was recorded on."
        )
    cells = np.stack([rows, cols], 1)
    try:
        return densify_cells(cells, costmap.passable, where=path, lines=rec.lines)
    except RosMapError as e:
        print(f"warning: expert path shown as recorded points only: {e}", file=sys.stderr)
        keep = np.r_[True, np.any(np.diff(cells, axis=0) != 0, axis=1)]
        return cells[keep]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("costmap", help="cost map: STEM.npy or STEM.yaml (or any map_server YAML)")
    p.add_argument("--start", nargs=2, type=float, required=True, metavar=("A", "B"), help="row col (or x y)")
    p.add_argument("--goal", nargs=2, type=float, required=True, metavar=("A", "B"), help="row col (or x y)")
    p.add_argument("--world", action="store_true", help="start/goal are world x y in metres")
    p.add_argument("--connectivity", type=int, choices=(4, 8), default=8)
    p.add_argument("--expert", help="expert path to overlay: CSV of world x,y metres or .npy of cells")
    p.add_argument("--background", help="a map_server YAML to draw on the left panel (default: passable)")
    p.add_argument("--out", help="PNG to write (default: COSTMAP stem + '_plan.png')")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    p.add_argument("--save-path", help="write the planned cells to this .npy")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.world:
        start, goal = tuple(args.start), tuple(args.goal)
    else:
        for name, v in (("start", args.start), ("goal", args.goal)):
            if any(float(x) != int(x) for x in v):
                parser.error(f"--{name} {v[0]:g} {v[1]:g}: cells must be integers (use --world for metres)")
        start = (int(args.start[0]), int(args.start[1]))
        goal = (int(args.goal[0]), int(args.goal[1]))
    try:
        cm = load_costmap(args.costmap)
        path = plan_on_costmap(cm, start, goal, args.connectivity, world=args.world)
        expert = load_expert(args.expert, cm) if args.expert else None
        background = load_ros_map(args.background) if args.background else None
    except (RosMapError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    result: dict = {"costmap": args.costmap, "resolution": cm.resolution, "origin": list(cm.origin)}
    if path is None:
        result["reachable"] = False
    else:
        result.update(
            reachable=True,
            start=[int(v) for v in path[0]],
            goal=[int(v) for v in path[-1]],
            cells=len(path),
            length_m=path_length(path, cm.resolution),
            cost=costmap_path_cost(cm, path),
        )
    if expert is not None:
        result["expert_cells"] = len(expert)
        if np.all(cm.passable[expert[:, 0], expert[:, 1]]):
            result["expert_cost"] = costmap_path_cost(cm, expert)
            result["expert_length_m"] = path_length(expert, cm.resolution)
    if path is not None and args.save_path:
        np.save(args.save_path, path)
        result["path_file"] = args.save_path
    if not args.no_plot:
        from deep_irl.plotting import plot_plan

        out = args.out or str(Path(args.costmap).with_suffix("")) + "_plan.png"
        title = "no path" if path is None else f"cost {result['cost']:.4g}, length {result['length_m']:.3g} m"
        result["png"] = str(plot_plan(background, cm, path, expert, out, title=title))
    if args.json:
        print(json.dumps(result))
    elif path is None:
        print(f"no path from {start} to {goal} on {args.costmap}")
    else:
        print(
            f"path: {result['cells']} cells from {tuple(result['start'])} to {tuple(result['goal'])}, "
            f"length {result['length_m']:.4g} m, cost {result['cost']:.6g}"
        )
        if "expert_cost" in result:
            print(
                f"expert: {result['expert_cells']} cells, length {result['expert_length_m']:.4g} m, "
                f"cost {result['expert_cost']:.6g}"
            )
        if "png" in result:
            print(f"figure: {result['png']}")
    return 0 if path is not None else 3


if __name__ == "__main__":
    sys.exit(main())
