"""Plan a car's path on an exported lattice reward and draw it with its headings.

Usage::

    python scripts/plan_on_lattice.py EXPORT_DIR [--data pkg://datasets/car_lattice.npz] [--map 3]
        [--path J] [--start K R C] [--goal R C] [--out plan.png]

The export folder (``deep-irl-export`` of a ``experiment=car_lattice`` run) holds the cell-cost
network (``reward.onnx``, read with onnxruntime: no training code), the primitive file it was
trained with (``primitives.json``, checked against the SHA-256 in the model card) and the learned
primitive penalties (model card). The planner is Dijkstra over lattice poses
(:func:`deep_irl.planning.search.least_cost_pose_path`): the cheapest primitive sequence
from the start pose (heading index K, row R, col C) to the goal cell (any heading), each primitive
costing len(p) x mean cell cost over its swept cells + w . phi(p). Without ``--start``/``--goal``
the first demonstration on the map (or demonstration ``--path J``) is planned and drawn beside the
expert's path.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from deep_irl.data import load_dataset
from deep_irl.export.loader import load_reward_model
from deep_irl.export.onnx_model import sha256
from deep_irl.mdp import StateLatticeMDP
from deep_irl.mdp.primitives import read_primitives
from deep_irl.planning.search import least_cost_pose_path, pose_path_cost, primitive_costs


def resolve(path: str) -> str:
    from deep_irl.app.common import resolve_path  # pkg:// names, wheel or checkout

    return str(resolve_path(path))


def plan(export: Path, features, passable, start, goal, feature_names=None):
    """(steps (L, 4), learned cost, primitives, cell cost) of the learned plan, or steps None."""
    model = load_reward_model(export)
    lat = model.card.get("lattice")
    if lat is None:
        raise SystemExit(f"{export}: the model card has no 'lattice' entry; export a car_lattice run")
    prim_file = export / lat["primitives_file"]
    if sha256(prim_file) != lat["primitives_sha256"]:
        raise SystemExit(f"{prim_file}: SHA-256 differs from the model card's; re-export the run")
    prims = read_primitives(prim_file)
    cost = model.cost(features, passable, feature_names=feature_names)
    cell = np.where(np.isfinite(cost), cost, 0.0)
    w = np.array([lat["primitive_weights"][n] for n in lat["primitive_features"]])
    edge = primitive_costs(cell, prims, w)
    H, W = passable.shape
    g = np.zeros((H, W), dtype=bool)
    g[goal] = True
    mdp = StateLatticeMDP(torch.from_numpy(passable), prims, goal_cells=torch.from_numpy(g))
    k, r, c = start
    s0 = (k * H + r) * W + c
    if not bool(mdp.state_mask.reshape(-1)[s0]):
        raise SystemExit(f"start pose {start} is impassable or a dead end on this map")
    res = least_cost_pose_path(mdp, 0, edge, s0, mdp.terminal[0].numpy())
    if res is None:
        return None, None, prims, cell, mdp, edge
    states, acts, total = res
    steps = np.stack([states // (H * W), (states // W) % H, states % W, np.r_[acts, -1]], 1)
    return steps, total, prims, cell, mdp, edge


def trace(steps: np.ndarray, prims) -> np.ndarray:
    """(x, y) in cells (col, row) of every primitive pose along a lattice path (for drawing)."""
    res = prims.grid_resolution
    pts = [(steps[0, 2], steps[0, 1])]
    for k, r, c, a in steps[:-1].tolist():
        for x, y, _ in prims.primitives[int(prims.table[k, a])].poses:
            pts.append((c + x / res, r - y / res))
    return np.array(pts)


def draw(out: str, cell, passable, steps, prims, expert=None, title: str = "") -> None:
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 5.6), dpi=130)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    img = np.ma.masked_where(~passable, cell)
    im = ax.imshow(img, cmap=colormaps["YlOrRd"].with_extremes(bad="black"), interpolation="nearest")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="learned cell cost (black: impassable)")
    for path, colour, style, label, lw in (
        (expert, "limegreen", "-", "expert", 5),
        (steps, "blue", "-", "plan", 2),
    ):
        if path is None:
            continue
        xy = trace(path, prims)
        ax.plot(xy[:, 0], xy[:, 1], style, color=colour, lw=lw, label=label, alpha=0.8 if lw > 2 else 1.0)
        ang = prims.heading_angles[path[:, 0]]
        rev = np.r_[prims.reverse[prims.table[path[:-1, 0], path[:-1, 3]]], False]
        ax.quiver(
            path[:, 2], path[:, 1], np.cos(ang), -np.sin(ang), color=np.where(rev, "magenta", colour).tolist(),
            angles="xy", scale_units="xy", scale=1.4, width=0.006, zorder=3,
        )  # fmt: skip
    if steps is not None:
        ax.plot(steps[0, 2], steps[0, 1], "o", color="blue", ms=9, mfc="none", mew=2)
        ax.plot(steps[-1, 2], steps[-1, 1], "x", color="blue", ms=10, mew=2)
    ax.set_xlim(-0.5, cell.shape[1] - 0.5)
    ax.set_ylim(cell.shape[0] - 0.5, -0.5)
    ax.set_xlabel("col (x)")
    ax.set_ylabel("row (-y)")
    ax.legend(loc="upper right", fontsize=8, title="arrows: heading (magenta: reversing)", title_fontsize=7)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("export", help="a deep-irl-export folder of a car_lattice run")
    p.add_argument(
        "--data", default="pkg://datasets/car_lattice.npz", help="lattice-path dataset with the map"
    )
    p.add_argument("--map", type=int, default=0, help="map index in the dataset")
    p.add_argument("--path", type=int, help="plan the query of this demonstration (its map, start and goal)")
    p.add_argument(
        "--start", type=int, nargs=3, metavar=("K", "R", "C"), help="start pose (heading index, row, col)"
    )
    p.add_argument("--goal", type=int, nargs=2, metavar=("R", "C"), help="goal cell")
    p.add_argument("--out", default="lattice_plan.png")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    args = p.parse_args(argv)
    ds = load_dataset(resolve(args.data))
    m = args.map if args.path is None else int(ds.traj_map[args.path])
    features, passable = ds.features[m], ds.passable[m]
    expert = None
    if args.start is None or args.goal is None:
        j = int(np.flatnonzero(ds.traj_map == m)[0]) if args.path is None else args.path
        expert = ds.paths[j]
        start, goal = tuple(int(v) for v in expert[0, :3]), tuple(int(v) for v in expert[-1, 1:3])
    else:
        start, goal = tuple(args.start), tuple(args.goal)
    steps, total, prims, cell, mdp, edge = plan(
        Path(args.export), features, passable, start, goal, feature_names=list(ds.feature_names)
    )
    result = {"map": m, "start": list(start), "goal": list(goal), "reachable": steps is not None}
    if steps is not None:
        used = prims.table[steps[:-1, 0], steps[:-1, 3]]
        result.update(
            primitives=len(used),
            learned_cost=total,
            turns=int(prims.features[used, 0].sum()),
            reverses=int(prims.features[used, 1].sum()),
            arrival_heading=int(steps[-1, 0]),
        )
        if expert is not None:
            H, W = passable.shape
            flat = lambda s: (s[:, 0] * H + s[:, 1]) * W + s[:, 2]  # noqa: E731
            result["expert_learned_cost"] = pose_path_cost(mdp, edge, flat(expert), expert[:-1, 3])
    title = f"map {m}: {result.get('primitives', 0)} primitives, learned cost {result.get('learned_cost', float('nan')):.3g}"
    draw(args.out, cell, passable, steps, prims, expert, title)
    result["png"] = args.out
    if args.json:
        print(json.dumps(result))
    else:
        print(" ".join(f"{k}={v}" for k, v in result.items()))
    return 0 if steps is not None else 3


if __name__ == "__main__":
    sys.exit(main())
