"""Train a cost on Nav2's warehouse map (1674 x 1006 cells at 0.03 m) from expert paths with the
likelihood objective, and judge it on held-out paths across the whole map.

    python scripts/run_warehouse.py                 # windows around the paths, goal-conditioned (~30 min)
    python scripts/run_warehouse.py --mode whole    # the whole map every step, no goals (~40 min)

The expert is deep_irl.data.worlds.map_expert's (clearance and free-space width, documented
there): 20 training, 20 validation and 20 test paths between ends 2-6 m apart, of at most 400
cells (12 m). Training: the default experiment's model and planner (a per-cell MLP with a
negative output; ``--mode windows``: reach_goal, each path planned over 1.5 its length, on a
window of its bounding box + --margin cells (16), --batch (4) paths per step; ``--mode whole``:
the whole map, no goals, horizon = the longest path) with the likelihood objective (deep_irl.planning.likelihood: no graph through the
planner), 100 steps, one thread, in a child process whose peak resident memory is recorded.
Held out, on the whole map: for every test path, the least-cost path the learned cost plans
between its ends (Dijkstra), its true cost against the expert's (success: within 10%) and its
modified Hausdorff distance to the expert's path; the same for the shortest path (uniform cost)
as a reference. Writes docs/results/warehouse.json, the learned cost map as
docs/img/warehouse_cost.png and a Nav2 map_server cost map into the run directory.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MARGIN = 16


def build_dataset(map_yaml: str, out: Path, seed: int, windows: bool, margin: int = MARGIN) -> Path:
    from deep_irl.data.worlds.map_expert import map_expert_dataset
    from deep_irl.io.ros_map import load_ros_map

    if not out.exists():
        t0 = time.perf_counter()
        ds = map_expert_dataset(
            load_ros_map(map_yaml),
            (20, 20, 20),
            seed=seed,
            min_m=2.0,
            max_m=6.0,
            max_states=400,
            margin=margin if windows else None,
        )
        ds.save(out)
        print(
            f"dataset: {len(ds)} paths on {ds.n_maps} maps, {time.perf_counter() - t0:.0f} s -> {out}",
            flush=True,
        )
    return out


def train(
    data: Path,
    run_dir: Path,
    steps: int,
    windows: bool,
    compile_: str = "auto",
    batch: int = 4,
    resume: bool = False,
) -> dict:
    overrides = [
        f"planner.compile={compile_}",
        f"data.path={data}",
        "data.split=[0.34,0.33,0.33]",
        "trainer.objective=likelihood",
        f"trainer.steps={steps}",
        "trainer.eval_every=25",
        "trainer.image_every=0",
        "trainer.log_every=5",
        "trainer.checkpoint_every=25",
        "trainer.track_visitation=false",
        "trainer.eval_train=false",
        "trainer.threads=1",
        "logger.enabled=false",
        f"hydra.run.dir={run_dir}",
        "trainer.resume=true" if resume else "overwrite=true",
    ]
    if windows:
        # eval_paths=false: held-out paths are planned once, in the trainer's final evaluation (on
        # the windows) and below on the whole map.
        overrides += [f"trainer.batch_maps={batch}", "trainer.eval_paths=false"]
    else:
        overrides += ["planner.reach_goal=false", "planner.horizon_factor=1.0", "trainer.batch_maps=1"]
        overrides += ["trainer.eval_paths=false"]
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-m", "deep_irl", "train", *overrides],
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20  # GiB (ru_maxrss is KiB)
    if res.returncode != 0:
        raise SystemExit(res.stdout[-3000:] + res.stderr[-3000:])
    metrics = json.loads((run_dir / "metrics.json").read_text())["metrics"]
    return {
        "wall_s": wall,
        "peak_gib": peak,
        "seconds_per_step": metrics["train_seconds"] / steps,
        "metrics": metrics,
    }


def test_paths(run_dir: Path) -> list[np.ndarray]:
    """The test split's expert paths in whole-map cells (each window shifted back by its corner)."""
    from deep_irl.app.common import load_data, load_splits, run_config

    cfg = run_config(run_dir / "checkpoints" / "last.safetensors")
    test = load_splits(cfg)[-1]
    whole = load_data(cfg)
    bounds = whole.meta.get("windows", {}).get("map_r0_r1_c0_c1")
    maps = whole.split_maps(list(cfg.data.split), seed=int(cfg.data.split_seed))[-1]  # the test part's
    out = []
    for j, p in enumerate(test.trajectories):
        corner = [bounds[maps[int(test.traj_map[j])]][k] for k in (1, 3)] if bounds else [0, 0]
        out.append(p + corner)
    return out


def judge(map_yaml: str, run_dir: Path) -> dict:
    """Plan every test path's ends on the whole map: learned cost and shortest path."""
    import torch

    from deep_irl.app.common import load_trained
    from deep_irl.data.worlds.map_expert import expert_cost, map_feature_stack
    from deep_irl.eval.metrics import modified_hausdorff
    from deep_irl.io.ros_map import load_ros_map
    from deep_irl.planning.search import least_cost_path, path_cost

    ros = load_ros_map(map_yaml)
    feats, passable = map_feature_stack(ros)
    true_cost = expert_cost(feats)
    model, _ = load_trained(run_dir, feats.shape[0])
    with torch.no_grad():
        learned = -model(torch.from_numpy(feats).unsqueeze(0))[0].double().numpy()
    rows = {"learned": [], "shortest": []}
    for path in test_paths(run_dir):
        for name, cost in (("learned", np.maximum(learned, 1e-6)), ("shortest", np.ones_like(true_cost))):
            plan = least_cost_path(passable, cost, tuple(path[0]), tuple(path[-1]))
            excess = path_cost(true_cost, plan) / path_cost(true_cost, path) - 1.0
            rows[name].append((excess, modified_hausdorff(plan, path)))
    out = {"n_paths": len(rows["learned"]), "resolution": ros.resolution}
    for name, r in rows.items():
        e, m = np.array(r).T
        out[name] = {
            "success_rate_10pct": float(np.mean(e <= 0.1)),
            "true_cost_excess_mean": float(e.mean()),
            "true_cost_excess_median": float(np.median(e)),
            "mhd_cells": float(m.mean()),
            "mhd_m": float(m.mean() * ros.resolution),
        }
    out["_maps"] = (learned, passable, ros, true_cost)
    return out


def picture(learned, passable, ros, out_png: Path, run_dir: Path, true_cost=None) -> None:
    """The learned cost map (log colour scale) beside the expert's, and a Nav2 cost map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from deep_irl.export.costmap import save_costmap

    save_costmap(
        run_dir / "costmaps" / "warehouse", np.where(passable, learned, np.inf), ros.resolution, ros.origin_xy
    )
    panels = [("learned cost", learned)] + (
        [("the expert's cost", true_cost)] if true_cost is not None else []
    )
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels) + 1, 6.5), squeeze=False)
    for ax, (title, cost) in zip(axes[0], panels, strict=True):
        ax.set_facecolor("black")
        c = np.where(passable, cost, np.nan)
        im = ax.imshow(c / np.nanmin(c), cmap="viridis", norm=LogNorm())
        ax.set_title(f"{title} (black: obstacles)", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, fraction=0.05, label="cost per cell / its minimum")
    fig.suptitle("Nav2's warehouse map, 1674 x 1006 cells at 0.03 m", fontsize=10)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default=str(ROOT.parent / "shared" / "nav2" / "maps" / "warehouse.yaml"))
    ap.add_argument("--mode", choices=["windows", "whole"], default="windows")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", action="store_true", help="continue the run from its last checkpoint")
    ap.add_argument(
        "--judge-only",
        action="store_true",
        help="no training: judge and draw the existing run again (its training figures kept from --json)",
    )
    ap.add_argument("--margin", type=int, default=MARGIN, help="windows: cells around each path")
    ap.add_argument("--batch", type=int, default=4, help="windows: paths per training step")
    ap.add_argument("--compile", default="auto", choices=["auto", "true", "false"], help="planner.compile")
    ap.add_argument("--out", default=str(ROOT / "outputs" / "warehouse"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "results" / "warehouse.json"))
    ap.add_argument("--png", default=str(ROOT / "docs" / "img" / "warehouse_cost.png"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    windows = args.mode == "windows"
    name = f"warehouse_expert_{f'win{args.margin}' if windows else 'whole'}_s{args.seed}.npz"
    data = build_dataset(args.map, out / name, args.seed, windows, args.margin)
    run_dir = out / f"run_{args.mode}"
    path = Path(args.json)
    doc = json.loads(path.read_text()) if path.exists() else {}
    if args.judge_only:
        old = doc.get(args.mode, {})
        run = {
            "wall_s": old.get("train_wall_s"),
            "peak_gib": old.get("peak_gib"),
            "seconds_per_step": old.get("seconds_per_step"),
            "metrics": json.loads((run_dir / "metrics.json").read_text())["metrics"],
        }
    else:
        run = train(data, run_dir, args.steps, windows, args.compile, args.batch, args.resume)
    held = judge(args.map, run_dir)
    learned, passable, ros, true_cost = held.pop("_maps")
    if windows:
        picture(learned, passable, ros, Path(args.png), run_dir, true_cost)
    m = run["metrics"]
    summary = {
        "mode": args.mode,
        "steps": args.steps,
        "seconds_per_step": run["seconds_per_step"],
        "train_wall_s": run["wall_s"],
        "peak_gib": run["peak_gib"],
        **{k: m.get(k) for k in ("val/nll", "test/nll", "test/success_rate", "test/mhd_cells") if k in m},
        "whole_map_test": held,
        "command": doc.get(args.mode, {}).get("command", "python scripts/run_warehouse.py")
        if args.judge_only
        else " ".join(["python scripts/run_warehouse.py", *(sys.argv[1:] if argv is None else argv)]),
    }
    print(json.dumps(summary, indent=1))
    doc[args.mode] = summary
    path.write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
