"""The results tables of docs/results.md: held-out metrics over seeds, on fresh maps per seed.

ObjectWorld and BinaryWorld: for each seed s, a fresh world of 16 maps of 32 x 32 (world seed s,
128 expert demonstrations of 8 states per map) is generated and split 8 / 4 / 4 into training,
validation and test maps (split seed s); each model trains with seed s on 16 or 128 of each
training map's demonstrations, is selected on the validation maps only, and is scored by the
expected value difference (EVD) on the 4 test maps. Rows:

* ``linear``, ``cell_mlp``, ``conv``: the project's presets (``experiment=<world>`` for cell_mlp,
  ``experiment=<world>_conv``, and ``model=linear`` on the world's preset);
* ``peer-style``: the project's own code run the way single-map MCE IRL libraries run (one
  training map per step, drawn at random, 800 steps: 100 visits per map; a state-only MLP
  of two 32-unit layers; finite horizon = the demonstrations' length, undiscounted; the
  visitation-matching gradient; the last model): what multi-map training buys;
* ``zero``: the zero reward (every policy's EVD reference).

Navigation: held-out success rate and modified Hausdorff distance on the shipped maps (each seed
trains with another seed on another split).

    python scripts/run_benchmarks.py                            # everything (hours on 2 cores)
    python scripts/run_benchmarks.py --only objectworld --demos 16 --jobs 2
    python scripts/run_benchmarks.py --report                   # tables from the runs finished so far

Writes docs/results/results_tables.md and docs/results/results.json (per-seed values; --out
elsewhere); docs/results.md quotes the tables. Each run is a plain ``deep-irl-train`` invocation
whose run directory stays under outputs/benchmarks/; a run that finished is not run again, so an
interrupted benchmark resumes where it stopped.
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

ROOT = Path(__file__).resolve().parents[1]
WORLDS = ("objectworld", "binaryworld")
WORLD_ROWS = ["linear", "cell_mlp", "conv", "peer-style"]
NAV_MODELS = ["linear", "cell_mlp", "conv"]
DEMOS = [16, 128]
FAST = ["trainer.threads=1", "logger.enabled=false", "trainer.image_every=0", "trainer.eval_train=false"]
# The peer's way: one random map a step (800 steps: 100 visits per training map),
# a state-only 2 x 32 MLP, finite horizon, the occupancy-matching gradient, the last model.
PEER = [
    "model=cell_mlp",
    "model.hidden=32",
    "model.depth=2",
    "planner.horizon=demos",
    "planner.gamma=null",
    "planner.align=end",
    "trainer.objective=visitation",
    "trainer.batch_maps=1",
    "trainer.steps=800",
    "trainer.select=last",
    "trainer.lr_schedule=constant",
    "trainer.early_stop_patience=0",
    "trainer.eval_every=800",
    "data.augment=none",
]


def world_file(world: str, seed: int, base: Path) -> Path:
    """The fresh world of seed ``seed`` (generated once, then reused)."""
    path = base / "worlds" / f"{world}_s{seed}.npz"
    if not path.exists():
        from deep_irl.data.experts import ExpertWorld
        from deep_irl.data.worlds import make_binaryworld, make_objectworld

        make = make_objectworld if world == "objectworld" else make_binaryworld
        t0 = time.perf_counter()
        make(ExpertWorld(n_maps=16, size=32, demos_per_map=128, demo_length=8, seed=seed)).save(path)
        print(f"  world {path.name}: {time.perf_counter() - t0:.0f} s", flush=True)
    return path


def row_overrides(world: str, row: str) -> list[str]:
    if row == "linear":
        return [f"experiment={world}", "model=linear"]
    if row == "cell_mlp":
        return [f"experiment={world}"]
    if row == "conv":
        return [f"experiment={world}_conv"]
    if row == "peer-style":
        return [f"experiment={world}", *PEER]
    raise ValueError(row)


def specs(
    only: list[str],
    seeds: list[int],
    demos: list[int],
    base: Path,
    ablation: list[int],
    peer: list[int],
    conv_overrides: tuple[str, ...] = (),
    rows: tuple[str, ...] = (),
) -> list[dict]:
    """The runs, seed by seed (a benchmark cut short still has every row of its first seeds).

    ``ablation``: demonstration counts that also run conv without augmentation;
    ``peer``: those that run the peer-style row; ``conv_overrides``: added to the conv rows' (a
    variant of the conv presets, screened on the validation maps: give it its own --runs-dir);
    ``rows``: only these world rows (all when empty)."""
    out = []
    for d in demos:
        for seed in seeds:
            for world in WORLDS:
                if only and world not in only:
                    continue
                rows_ = [r for r in WORLD_ROWS if r != "peer-style" or d in peer]
                rows_ += ["conv-no-augment"] if d in ablation else []
                for row in [r for r in rows_ if not rows or r in rows]:
                    ov = row_overrides(world, "conv" if row == "conv-no-augment" else row)
                    if row in ("conv", "conv-no-augment"):
                        ov = [*ov, *conv_overrides]
                    if row == "conv-no-augment":
                        ov = [*ov, "data.augment=none"]
                    ov += [f"data.path={world_file(world, seed, base)}", f"data.demos_per_map={d}"]
                    out.append({"world": world, "demos": d, "row": row, "seed": seed, "overrides": ov})
    if not only or "navigation" in only:
        for model in NAV_MODELS:
            for seed in seeds:
                ov = ["experiment=navigation", f"model={model}", "model.output=negative"]
                out.append(
                    {"world": "navigation", "demos": None, "row": model, "seed": seed, "overrides": ov}
                )
    return out


def run_name(spec: dict) -> str:
    return f"{spec['world']}_{spec['row']}_d{spec['demos']}_s{spec['seed']}"


def config_changes(run_dir: Path, overrides: list[str]) -> list[str]:
    """How the config these overrides compose today differs from the one a finished run in
    ``run_dir`` recorded (its ``config.yaml``), by the resume rule of deep_irl.app.rundir: keys
    that define the experiment only, so a preset edited since the run counts, where it ran does
    not."""
    import yaml
    from omegaconf import OmegaConf

    from deep_irl.app.rundir import config_differences
    from deep_irl.app.train import compose_config

    recorded = run_dir / "config.yaml"
    if not recorded.exists():
        return ["config.yaml: (absent)"]
    new = OmegaConf.to_container(compose_config(overrides), resolve=True)
    return config_differences(yaml.safe_load(recorded.read_text()), new)


def run_one(spec: dict, base: Path) -> dict:
    """Train one run, or reuse it when ``<runs-dir>/runs/<name>`` holds a finished run of the
    same config (a run of the same name and another config, e.g. a preset edited since, is an
    error, not a silent reuse: a variant needs its own --runs-dir)."""
    name = run_name(spec)
    run_dir = base / "runs" / name
    done = run_dir / "metrics.json"
    wanted = [*spec["overrides"], f"seed={spec['seed']}", f"data.split_seed={spec['seed']}", *FAST]
    if done.exists():
        changes = config_changes(run_dir, wanted)
        if changes:
            raise RuntimeError(
                f"{run_dir} holds a finished run of another config ({'; '.join(changes)}): give "
                "this variant its own --runs-dir, or delete that run to retrain it"
            )
    else:
        cmd = [
            sys.executable,
            "-m",
            "deep_irl.app.train",
            *wanted,
            f"hydra.run.dir={run_dir}",
            "overwrite=true",
        ]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
        if res.returncode != 0:
            raise RuntimeError(f"{name} failed:\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}")
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", flush=True)
    metrics = json.loads(done.read_text())["metrics"]
    return {
        **{k: v for k, v in spec.items() if k != "overrides"},
        "overrides": spec["overrides"],
        "metrics": metrics,
    }


def zero_reward_evd(world: str, seed: int, base: Path) -> float:
    """EVD of the zero reward on the seed's test maps (the scale of the table)."""
    import torch

    from deep_irl.data import Problem, load_dataset
    from deep_irl.eval.metrics import expected_value_difference

    ds = load_dataset(world_file(world, seed, base))
    test = ds.split([0.5, 0.25, 0.25], seed=seed)[2]
    b = Problem(test).batch()
    zero = torch.zeros_like(b.true_reward)
    return float(expected_value_difference(b.mdp, b.true_reward, zero, float(ds.meta["gamma"])).mean())


def _ms(values: list[float], fmt: str = "{:.3f}") -> str:
    v = np.asarray(values, dtype=float)
    return f"{fmt.format(v.mean())} ± {fmt.format(v.std(ddof=1))}" if len(v) > 1 else fmt.format(v.mean())


def tables(results: list[dict], zero: dict, seeds: list[int], command: str) -> str:
    lines = [
        "## Held-out EVD over fresh worlds",
        "",
        textwrap.fill(
            f"Made by `{command}`. Each cell: mean ± sd (sample standard deviation) over seeds {seeds}; "
            "seed s generates world s (16 fresh maps of 32 x 32), splits it 8 / 4 / 4 with split seed s, and "
            "trains with seed s. Scored on the 4 test maps; hyperparameters and the reported model were "
            "chosen on the validation maps only. Lower is better. Per-seed values: docs/results/results.json.",
            100,
            break_long_words=False,
            break_on_hyphens=False,
        ),
        "",
    ]
    for world in WORLDS:
        rows = [r for r in results if r["world"] == world]
        if not rows:
            continue
        present = [w for w in WORLD_ROWS + ["conv-no-augment"] if any(r["row"] == w for r in rows)]
        lines += [f"### {world}", "", "| demos / map | " + " | ".join(present) + " | zero reward |"]
        lines.append("|---" * (len(present) + 2) + "|")
        for d in sorted({r["demos"] for r in rows}):
            cells = []
            for m in present:
                vals = [r["metrics"]["test/evd"] for r in rows if r["demos"] == d and r["row"] == m]
                short = f" (n = {len(vals)})" if 0 < len(vals) < len(seeds) else ""
                cells.append(_ms(vals) + short if vals else "")
            z = [zero[(world, s)] for s in seeds if (world, s) in zero]
            lines.append(f"| {d} | " + " | ".join(cells) + f" | {_ms(z) if z else ''} |")
        lines.append("")
    nav = [r for r in results if r["world"] == "navigation"]
    if nav:
        lines += [
            "### navigation: held-out planned paths",
            "",
            "| model | success rate | MHD (cells) | MHD (m) | reach rate | true-cost excess | NLL |",
            "|---|---|---|---|---|---|---|",
        ]
        for m in NAV_MODELS:
            rs = [r["metrics"] for r in nav if r["row"] == m]
            if rs:
                lines.append(
                    f"| {m} | {_ms([x['test/success_rate'] for x in rs])} | {_ms([x['test/mhd_cells'] for x in rs])} | "
                    f"{_ms([x['test/mhd_m'] for x in rs])} | {_ms([x['test/reach_rate'] for x in rs])} | "
                    f"{_ms([x.get('test/true_cost_excess', float('nan')) for x in rs])} | "
                    f"{_ms([x['test/nll'] for x in rs], '{:.2f}')} |"
                )
        lines.append("")
    secs = [r["metrics"]["train_seconds"] for r in results] or [float("nan")]
    lines += [
        f"Training time per run: median {np.median(secs):.0f} s, max {np.max(secs):.0f} s "
        "(one thread each, on this 2-core machine).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=[], help="objectworld, binaryworld, navigation")
    ap.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2, 3, 4])
    ap.add_argument("--demos", nargs="*", type=int, default=DEMOS)
    ap.add_argument(
        "--ablation", nargs="*", type=int, default=DEMOS, help="demos counts with conv-no-augment"
    )
    ap.add_argument("--peer", nargs="*", type=int, default=DEMOS, help="demos counts with the peer-style row")
    ap.add_argument("--report", action="store_true", help="tables from the finished runs only (run nothing)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "docs" / "results"))
    ap.add_argument("--runs-dir", default=str(ROOT / "outputs" / "benchmarks"))
    ap.add_argument(
        "--conv-overrides",
        nargs="*",
        default=[],
        help="overrides added to the conv rows (a variant; use its own --runs-dir), e.g. model.pointwise=2",
    )
    ap.add_argument(
        "--rows",
        nargs="*",
        default=[],
        help="only these world rows (linear cell_mlp conv peer-style conv-no-augment)",
    )
    args = ap.parse_args(argv)
    base = Path(args.runs_dir)
    todo = specs(
        args.only,
        args.seeds,
        args.demos,
        base,
        args.ablation,
        args.peer,
        tuple(args.conv_overrides),
        tuple(args.rows),
    )
    print(f"{len(todo)} runs", flush=True)
    if args.report:
        results = [run_one(s, base) for s in todo if (base / "runs" / run_name(s) / "metrics.json").exists()]
        print(f"{len(results)} finished", flush=True)
    else:
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(lambda s: run_one(s, base), todo))
    seeds = sorted({r["seed"] for r in results if r["world"] in WORLDS})
    zero = {
        (w, s): zero_reward_evd(w, s, base) for w in WORLDS if not args.only or w in args.only for s in seeds
    }
    command = "python scripts/run_benchmarks.py" + "".join(
        f" {flag} {' '.join(map(str, v))}"
        for flag, v, default in (
            ("--only", args.only, []),
            ("--seeds", args.seeds, [0, 1, 2, 3, 4]),
            ("--demos", args.demos, DEMOS),
            ("--ablation", args.ablation, DEMOS),
            ("--peer", args.peer, DEMOS),
            ("--conv-overrides", args.conv_overrides, []),
            ("--rows", args.rows, []),
        )
        if v != default
    )
    md = tables(results, zero, seeds, command)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(
        json.dumps(
            {
                "command": command,
                "zero_reward_evd": {f"{w}_s{s}": v for (w, s), v in zero.items()},
                "runs": results,
            },
            indent=2,
        )
    )
    (out / "results_tables.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
