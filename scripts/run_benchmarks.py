"""The results tables of docs/results.md: held-out metrics over seeds for every model.

ObjectWorld and BinaryWorld (32 x 32, 8 / 32 / 128 demonstrations of 8 states per training map):
held-out EVD of linear, cell_mlp and conv (Deep MaxEnt IRL) and of the apprenticeship-learning
baseline (Abbeel & Ng 2004, linear reward, projection method). Navigation: held-out success rate
and modified Hausdorff distance of each model. Each seed changes the training seed *and* the
map split (so held-out maps differ between seeds).

    python scripts/run_benchmarks.py                 # everything (~30 min on 2 cores)
    python scripts/run_benchmarks.py --only navigation --seeds 0 1 2
    python scripts/run_benchmarks.py --jobs 2        # two runs at a time (one thread each)

Writes docs/results.md and docs/results.json (use --out to write elsewhere). Each run is a
plain ``deep-irl-train`` invocation; its run directory is kept under outputs/benchmarks/.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WORLD_MODELS = ["linear", "cell_mlp", "conv", "apprenticeship"]
NAV_MODELS = ["linear", "cell_mlp", "conv"]
DEMOS = [8, 32, 128]


def runs(only: list[str], seeds: list[int]) -> list[dict]:
    out = []
    for world in ("objectworld", "binaryworld"):
        if only and world not in only:
            continue
        for demos in DEMOS:
            for model in WORLD_MODELS:
                for seed in seeds:
                    ov = [
                        f"experiment={world}",
                        f"data.demos_per_map={demos}",
                        f"seed={seed}",
                        f"data.split_seed={seed}",
                    ]
                    if model == "apprenticeship":
                        ov += ["model=linear", "trainer.algorithm=apprenticeship"]
                    else:
                        ov += [f"model={model}"]
                    out.append(
                        {"world": world, "demos": demos, "model": model, "seed": seed, "overrides": ov}
                    )
    if not only or "navigation" in only:
        for model in NAV_MODELS:
            for seed in seeds:
                ov = [
                    "experiment=navigation",
                    f"model={model}",
                    "model.output=negative",
                    f"seed={seed}",
                    f"data.split_seed={seed}",
                ]
                out.append(
                    {"world": "navigation", "demos": None, "model": model, "seed": seed, "overrides": ov}
                )
    return out


def run_one(spec: dict, base: Path) -> dict:
    name = f"{spec['world']}_{spec['model']}_d{spec['demos']}_s{spec['seed']}"
    run_dir = base / name
    done = run_dir / "metrics.json"
    if not done.exists():
        cmd = [
            sys.executable,
            "-m",
            "deep_irl.app.train",
            *spec["overrides"],
            f"hydra.run.dir={run_dir}",
            "trainer.threads=1",
            "logger.enabled=false",
            "trainer.eval_every=0",
            "trainer.image_every=0",
        ]
        t0 = time.perf_counter()
        res = subprocess.run(
            cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}
        )
        if res.returncode != 0:
            raise RuntimeError(f"{name} failed:\n{res.stderr[-3000:]}")
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", flush=True)
    metrics = json.loads(done.read_text())["metrics"]
    return {
        **{k: v for k, v in spec.items() if k != "overrides"},
        "run_dir": str(run_dir),
        "metrics": metrics,
    }


def _ms(values: list[float], fmt: str = "{:.3f}") -> str:
    v = np.asarray(values, dtype=float)
    return f"{fmt.format(v.mean())} ± {fmt.format(v.std(ddof=0))}" if len(v) > 1 else fmt.format(v.mean())


def tables(results: list[dict], seeds: list[int], command: str) -> str:
    lines = [
        "# Results",
        "",
        f"Made by `{command}` (each cell: mean ± std over seeds {seeds}; every seed",
        "trains with another seed on another map split). Held-out = the test maps of each split.",
        "",
    ]
    for world in ("objectworld", "binaryworld"):
        rows = [r for r in results if r["world"] == world]
        if not rows:
            continue
        lines += [
            f"## {world}: held-out EVD (lower is better)",
            "",
            "| demos / map | " + " | ".join(WORLD_MODELS) + " |",
            "|---" * (len(WORLD_MODELS) + 1) + "|",
        ]
        for d in DEMOS:
            cells = []
            for m in WORLD_MODELS:
                vals = [r["metrics"]["test/evd"] for r in rows if r["demos"] == d and r["model"] == m]
                cells.append(_ms(vals) if vals else "")
            lines.append(f"| {d} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "Held-out demonstration NLL (nats per demonstration) at 128 demonstrations: "
            + ", ".join(
                f"{m} {_ms([r['metrics']['test/nll'] for r in rows if r['demos'] == 128 and r['model'] == m], '{:.2f}')}"
                for m in WORLD_MODELS
                if any(r["demos"] == 128 and r["model"] == m for r in rows)
            ),
            "",
        ]
    nav = [r for r in results if r["world"] == "navigation"]
    if nav:
        lines += [
            "## navigation: held-out planned paths",
            "",
            "| model | success rate | MHD (cells) | MHD (m) | reach rate | true-cost excess | NLL |",
            "|---|---|---|---|---|---|---|",
        ]
        for m in NAV_MODELS:
            rs = [r["metrics"] for r in nav if r["model"] == m]
            if rs:
                lines.append(
                    f"| {m} | {_ms([x['test/success_rate'] for x in rs])} | {_ms([x['test/mhd_cells'] for x in rs])} | "
                    f"{_ms([x['test/mhd_m'] for x in rs])} | {_ms([x['test/reach_rate'] for x in rs])} | "
                    f"{_ms([x.get('test/true_cost_excess', float('nan')) for x in rs])} | "
                    f"{_ms([x['test/nll'] for x in rs], '{:.2f}')} |"
                )
        lines.append("")
    secs = [r["metrics"]["train_seconds"] for r in results]
    lines += [
        f"Training time per run: median {np.median(secs):.0f} s, max {np.max(secs):.0f} s "
        "(one thread each, this 2-core machine).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=[], help="objectworld, binaryworld, navigation")
    ap.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--runs-dir", default=str(ROOT / "outputs" / "benchmarks"))
    args = ap.parse_args(argv)
    specs = runs(args.only, args.seeds)
    print(f"{len(specs)} runs")
    base = Path(args.runs_dir)
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(lambda s: run_one(s, base), specs))
    command = (
        "python scripts/run_benchmarks.py"
        + (f" --only {' '.join(args.only)}" if args.only else "")
        + (f" --seeds {' '.join(map(str, args.seeds))}" if args.seeds != [0, 1, 2] else "")
    )
    md = tables(results, args.seeds, command)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(md)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    print(md)


if __name__ == "__main__":
    main()
