"""The results table of docs/car_lattice.md: the learned lattice reward against the grid model
trained on the same paths projected to cells, over seeds.

For each seed (training seed and map split): ``deep-irl-train experiment=car_lattice`` and
``deep-irl-train experiment=navigation data.path=<the projected paths>`` (cell_mlp, costs,
reach_goal), both judged on the same held-out maps. The grid model's planned paths are then checked
for drivability (:func:`deep_irl.eval.pose_lattice.drivable`): can a car with the lattice's turning
radius, starting in the expert's heading, follow the path within 0 / 1 cells of it?

    python scripts/run_car_lattice.py --seeds 0 1 2 --jobs 2

Writes docs/car_lattice_results.md and docs/results/car_lattice_results.json (``--out STEM``
elsewhere: STEM.md, and STEM.json in a results/ folder beside it); run directories stay under
outputs/car_lattice/.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "car_lattice.npz"


def train(overrides: list[str], run_dir: Path) -> dict:
    done = run_dir / "metrics.json"
    if not done.exists():
        cmd = [sys.executable, "-m", "deep_irl.app.train", *overrides, f"hydra.run.dir={run_dir}"]
        cmd += ["trainer.threads=1", "logger.enabled=false", "trainer.eval_every=0"]
        t0 = time.perf_counter()
        res = subprocess.run(
            cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}
        )
        if res.returncode != 0:
            raise RuntimeError(f"{run_dir.name} failed:\n{res.stderr[-3000:]}")
        print(f"  {run_dir.name}: {time.perf_counter() - t0:.0f} s", flush=True)
    return json.loads(done.read_text())["metrics"]


@torch.no_grad()
def drivability(grid_run: Path, cells_path: Path, seed: int) -> dict:
    """Share of the grid model's held-out planned paths a car can follow (tube 0 and 1 cell)."""
    from deep_irl.app.common import load_trained
    from deep_irl.data import Problem, load_dataset
    from deep_irl.data.base import group_split as _group_split
    from deep_irl.eval.metrics import planned_paths
    from deep_irl.eval.pose_lattice import drivable
    from deep_irl.planning import PlannerSpec

    lat = load_dataset(DATA)
    grid = load_dataset(cells_path)
    kept = grid.meta["kept_paths"]
    _, _, test_maps = _group_split(grid.n_maps, grid.map_group, [0.6, 0.2, 0.2], seed)
    test = grid.subset(test_maps)
    model, cfg = load_trained(grid_run, len(grid.feature_names))
    p = Problem(
        test, PlannerSpec(horizon="demos", horizon_factor=float(cfg.planner.horizon_factor), reach_goal=True)
    )
    b = p.batch()
    planned = planned_paths(b.mdp, model(b.features), b.demos)
    order = [j for j in range(len(grid)) if int(grid.traj_map[j]) in set(test_maps)]
    ok = {0: [], 1: []}
    for (cells, reached), j in zip(planned, order, strict=True):
        path = lat.paths[kept[j]]
        m = int(lat.traj_map[kept[j]])
        goal = tuple(int(v) for v in path[-1, 1:3])
        for tube in ok:
            ok[tube].append(
                bool(reached)
                and drivable(lat.passable[m], cells, lat.primitives, int(path[0, 0]), goal, tube)
            )
    return {f"drivable_tube{t}": float(np.mean(v)) for t, v in ok.items()} | {"n_paths": len(order)}


def _ms(v, fmt="{:.3f}"):
    v = np.asarray(v, dtype=float)
    return f"{fmt.format(v.mean())} ± {fmt.format(v.std())}" if len(v) > 1 else fmt.format(v.mean())


def table(rows: list[dict], seeds: list[int], command: str, dropped: int) -> str:
    lat = [r["lattice"] for r in rows]
    grid = [r["grid"] for r in rows]
    drv = [r["drivability"] for r in rows]
    g = lambda rs, k: [x[k] for x in rs]  # noqa: E731
    lines = [
        "# Car lattice results",
        "",
        textwrap.fill(
            f"Made by `{command}` (mean ± std over seeds {seeds}; each seed trains with another seed on another "
            "map split, by terrain; held-out = the test maps). The grid model is trained on the same paths "
            f"projected to the cells they sweep ({dropped} of the dataset's paths squeeze diagonally between two "
            "blocked cells and cannot be projected; they are left out of its data).",
            100,
            break_long_words=False,
            break_on_hyphens=False,
        ),
        "",
        "| model | success | MHD (cells) | reach | true-cost excess | heading error (deg) | turn share (expert) | reverse share (expert) | NLL | drivable (tube 0 / 1) |",
        "|---|---|---|---|---|---|---|---|---|---|",
        "| lattice reward (cell_mlp + primitive penalties) | "
        + " | ".join(
            [
                _ms(g(lat, "test/success_rate")),
                _ms(g(lat, "test/mhd_cells")),
                _ms(g(lat, "test/reach_rate")),
                _ms(g(lat, "test/true_cost_excess"), "{:.4f}"),
                _ms(g(lat, "test/heading_error_deg"), "{:.1f}"),
                f"{_ms(g(lat, 'test/turn_share'))} ({_ms(g(lat, 'test/expert_turn_share'))})",
                f"{_ms(g(lat, 'test/reverse_share'))} ({_ms(g(lat, 'test/expert_reverse_share'))})",
                _ms(g(lat, "test/nll"), "{:.2f}"),
                "1.000 / 1.000 (by construction)",
            ]
        )
        + " |",
        "| grid cell_mlp on projected paths | "
        + " | ".join(
            [
                _ms(g(grid, "test/success_rate")) + " (cell cost only)",
                _ms(g(grid, "test/mhd_cells")),
                _ms(g(grid, "test/reach_rate")),
                _ms(g(grid, "test/true_cost_excess"), "{:.4f}") + " (cell cost only)",
                "n/a",
                "n/a",
                "n/a",
                _ms(g(grid, "test/nll"), "{:.2f}") + " (cell paths)",
                f"{_ms(g(drv, 'drivable_tube0'))} / {_ms(g(drv, 'drivable_tube1'))}",
            ]
        )
        + " |",
        "",
        "Learned primitive penalties (true: turn 0.5, reverse 4.0, heading change 0.5 per rad; MaxEnt",
        "learns the reward up to the demonstrations' temperature, so the scale is free, the ranking is not):",
        "",
        "| seed | turn | reverse | heading change | turn < reverse |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        m = r["lattice"]
        w = [m[f"test/primitive_weight/{k}"] for k in ("turn", "reverse", "heading_change")]
        lines.append(
            f"| {r['seed']} | {w[0]:.3f} | {w[1]:.3f} | {w[2]:.3f} | {'yes' if w[0] < w[1] else 'no'} |"
        )
    secs = [r["lattice"]["train_seconds"] for r in rows]
    lines += [
        "",
        f"Lattice training time per run: {_ms(secs, '{:.0f}')} s (one thread, this shared 2-core machine).",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "car_lattice_results"))
    ap.add_argument("--runs", default=str(ROOT / "outputs" / "car_lattice"))
    args = ap.parse_args(argv)
    base = Path(args.runs)
    base.mkdir(parents=True, exist_ok=True)
    from deep_irl.data import load_dataset

    cells = base / "car_lattice_cells.npz"
    grid_ds = load_dataset(DATA).to_grid(drop_unprojectable=True)
    grid_ds.save(cells)
    jobs = []
    for s in args.seeds:
        common = [f"seed={s}", f"data.split_seed={s}"]
        jobs.append((s, "lattice", ["experiment=car_lattice", *common], base / f"lattice_s{s}"))
        jobs.append(
            (
                s,
                "grid",
                ["experiment=navigation", f"data.path={cells}", "model.output=negative", *common],
                base / f"grid_s{s}",
            )
        )
    with ThreadPoolExecutor(args.jobs) as pool:
        metrics = list(pool.map(lambda j: train(j[2], j[3]), jobs))
    rows = []
    for s in args.seeds:
        got = {kind: m for (seed, kind, _, _), m in zip(jobs, metrics, strict=True) if seed == s}
        rows.append({"seed": s, **got, "drivability": drivability(base / f"grid_s{s}", cells, s)})
    command = "python scripts/run_car_lattice.py --seeds " + " ".join(map(str, args.seeds))
    text = table(rows, args.seeds, command, int(grid_ds.meta["dropped_paths"]))
    Path(args.out + ".md").write_text(text)
    out_json = Path(args.out).parent / "results" / (Path(args.out).name + ".json")
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(rows, indent=1, default=float))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
