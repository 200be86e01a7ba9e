"""Windows around demonstrations against whole maps, on a world where whole-map training fits:
held-out metrics over training seeds and time per step.

    python scripts/run_windows.py                       # 3 seeds x {whole maps, windows}, ~30 min on 2 cores
    python scripts/run_windows.py --seeds 0 --steps 20  # a quick look

The world: deep_irl.data.worlds.make_navigation with 256 x 256 maps (12 terrains x 2 goals, 2-3
expert paths per goal, starts 8-20 m from their goal: local demonstrations on large maps),
generated once into --out. Each training seed trains the navigation preset (reach_goal, the
visitation objective, cell_mlp) once on the whole maps and once with data.windows=--margin; both
are judged on the same held-out maps, whole (the test split's NLL, success rate and MHD). Writes
docs/results/windows.json and prints the table docs/planner.md shows.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("test/nll", "test/success_rate", "test/mhd_cells", "test/true_cost_excess")


def world(out: Path) -> Path:
    path = out / "navigation_256.npz"
    if not path.exists():
        from deep_irl.data.worlds import make_navigation

        make_navigation(
            n_terrains=12,
            size=256,
            goals_per_terrain=2,
            paths_per_goal=(2, 3),
            seed=0,
            min_separation_m=8.0,
            max_separation_m=20.0,
        ).save(path)
    return path


def train(data: Path, run: Path, seed: int, steps: int, margin: int | None) -> dict:
    if not (run / "metrics.json").exists():
        overrides = [
            f"data.path={data}",
            f"seed={seed}",
            f"trainer.steps={steps}",
            "trainer.batch_maps=8",
            "trainer.eval_every=0",
            "trainer.eval_train=false",
            "trainer.image_every=0",
            "trainer.checkpoint_every=0",
            "trainer.threads=1",
            "planner.compile=false",  # eager: both modes on the same kernels (the whole maps would compile under auto)
            "logger.enabled=false",
            f"hydra.run.dir={run}",
            "overwrite=true",
        ]
        if margin is not None:
            overrides.append(f"data.windows={margin}")
        res = subprocess.run(
            [sys.executable, "-m", "deep_irl", "train", *overrides],
            cwd=ROOT,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
            capture_output=True,
            text=True,
        )
        if res.returncode != 0:
            raise SystemExit(res.stdout[-3000:] + res.stderr[-3000:])
    m = json.loads((run / "metrics.json").read_text())["metrics"]
    return {"seconds_per_step": m["train_seconds"] / m["steps"], **{k: m.get(k) for k in METRICS}}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--margin", type=int, default=16)
    ap.add_argument("--out", default=str(ROOT / "outputs" / "windows"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "results" / "windows.json"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = world(out)
    rows = []
    for seed in args.seeds:
        for mode, margin in (("whole maps", None), (f"windows {args.margin}", args.margin)):
            tag = "whole" if margin is None else f"win{margin}"
            r = train(data, out / f"{tag}_s{seed}_t{args.steps}", seed, args.steps, margin)
            rows.append({"seed": seed, "mode": mode, **r})
            print(json.dumps(rows[-1]), flush=True)
    summary = {}
    for mode in dict.fromkeys(r["mode"] for r in rows):
        sel = [r for r in rows if r["mode"] == mode]
        summary[mode] = {
            k: (float(np.mean([r[k] for r in sel])), float(np.std([r[k] for r in sel])))
            for k in ("seconds_per_step", *METRICS)
            if all(r[k] is not None for r in sel)
        }
    modes = list(summary)
    whole, win = summary[modes[0]], summary[modes[1]]
    within = {k: abs(win[k][0] - whole[k][0]) <= whole[k][1] for k in METRICS if k in whole and k in win}
    speedup = whole["seconds_per_step"][0] / win["seconds_per_step"][0]
    print(f"\n| mode | s/step | {' | '.join(METRICS)} |\n|---|---|{'---|' * len(METRICS)}")
    for mode, s in summary.items():
        cells = " | ".join(f"{s[k][0]:.4g} ± {s[k][1]:.2g}" for k in METRICS if k in s)
        print(f"| {mode} | {s['seconds_per_step'][0]:.3f} | {cells} |")
    print(f"\nwindows {speedup:.1f}x faster per step; within one std of whole maps: {within}")
    doc = {
        "argv": sys.argv[1:],
        "rows": rows,
        "summary": summary,
        "speedup": speedup,
        "within_one_std": within,
    }
    Path(args.json).write_text(json.dumps(doc, indent=1))
    return doc


if __name__ == "__main__":
    main()
