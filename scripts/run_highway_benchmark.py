"""The highway lattice results table (docs/highway_lattice_results.md): lattice IRL over seeds, judged by
driving.

For each seed: ``deep-irl-train experiment=highway_lattice seed=S data.split_seed=S`` (the split
by episode changes with the seed), then ``deep-irl-eval`` drives highway-env for K seeded episodes
(the same evaluation seeds for every policy) with the policy that plans on the lattice under the
learned reward. The expert, IDLE and random baselines are driven once, on the same episodes.

    python scripts/run_highway_benchmark.py                      # 3 seeds, 50 episodes (~25 min)
    python scripts/run_highway_benchmark.py --seeds 0 --episodes 5 --out /tmp/hw   # a quick look

Writes docs/highway_lattice_results.md and docs/results/highway_lattice_results.json (``--out``
elsewhere: the page in <out>, the JSON in <out>/results).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def sh(args: list[str]) -> None:
    res = subprocess.run(
        [sys.executable, "-m", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed:\n{res.stderr[-3000:]}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--eval-seed", type=int, default=1000)
    ap.add_argument("--model", default="cell_mlp")
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--runs-dir", default=str(ROOT / "outputs" / "benchmarks"))
    ap.add_argument(
        "--render",
        action="store_true",
        help="only rebuild the table from <out>/results/highway_lattice_results.json",
    )
    args = ap.parse_args(argv)
    if args.render:
        rows = json.loads((Path(args.out) / "results" / "highway_lattice_results.json").read_text())
        (Path(args.out) / "highway_lattice_results.md").write_text(table(rows, args))
        return
    per_seed = []
    for i, seed in enumerate(args.seeds):
        run = Path(args.runs_dir) / f"highway_{args.model}_s{seed}"
        if not (run / "metrics.json").exists():
            sh(
                [
                    "deep_irl.app.train",
                    "experiment=highway_lattice",
                    f"model={args.model}",
                    f"seed={seed}",
                    f"data.split_seed={seed}",
                    f"hydra.run.dir={run}",
                    "trainer.threads=1",
                ]
            )
        baselines = "[expert,idle,random]" if i == 0 else "[]"
        sh(
            [
                "deep_irl.app.evaluate",
                f"ckpt={run}",
                "split=test",
                f"driving.episodes={args.episodes}",
                f"driving.seed={args.eval_seed}",
                f"driving.baselines={baselines}",
                f"driving.record={i == 0}",
            ]
        )
        per_seed.append(json.loads((run / "eval_test.json").read_text()))
        print(
            f"seed {seed}: learned crash rate {per_seed[-1]['driving/learned/crash_rate']:.2f}, "
            f"return {per_seed[-1]['driving/learned/mean_return']:.2f}, "
            f"action accuracy {per_seed[-1].get('action_accuracy', float('nan')):.3f}",
            flush=True,
        )
    md = table(per_seed, args)
    out = Path(args.out)
    (out / "results").mkdir(parents=True, exist_ok=True)
    (out / "highway_lattice_results.md").write_text(md)
    (out / "results" / "highway_lattice_results.json").write_text(json.dumps(per_seed, indent=2))
    print(md)


def _ms(xs: list[float], fmt: str = "{:.3f}") -> str:
    v = np.asarray(xs, dtype=float)
    return f"{fmt.format(v.mean())} ± {fmt.format(v.std())}" if len(v) > 1 else fmt.format(v.mean())


def _para(text: str) -> str:
    """A paragraph of the page, wrapped at the docs' 100 characters."""
    return textwrap.fill(text, 100, break_long_words=False, break_on_hyphens=False)


def table(rows: list[dict], args) -> str:
    cmd = "python scripts/run_highway_benchmark.py"
    if args.seeds != [0, 1, 2] or args.episodes != 50:
        cmd += f" --seeds {' '.join(map(str, args.seeds))} --episodes {args.episodes}"
    keys = ["crash_rate", "mean_return", "mean_speed", "right_lane_share"]
    lines = [
        "# Highway lattice: learned reward, judged by driving",
        "",
        _para(
            f"Made by `{cmd}`: {len(rows)} training seed(s) (each with its own split by episode), "
            f"{args.episodes} evaluation episodes each (highway-fast-v0, evaluation seeds "
            f"{args.eval_seed}..{args.eval_seed + args.episodes - 1}, the expert's settings of docs/highway.md). "
            "Learned: mean ± std over seeds; baselines are driven once on the same episodes."
        ),
        "",
        "| policy | crash rate | mean return | mean speed (m/s) | right-lane share |",
        "|---|---|---|---|---|",
        "| learned (lattice planner, learned reward) | "
        + " | ".join(_ms([r[f"driving/learned/{k}"] for r in rows]) for k in keys)
        + " |",
    ]
    for b in ("expert", "idle", "random"):
        if f"driving/{b}/crash_rate" in rows[0]:
            lines.append(f"| {b} | " + " | ".join(f"{rows[0][f'driving/{b}/{k}']:.3f}" for k in keys) + " |")
    lines += [
        "",
        _para(
            "Held-out decisions (test episodes): action accuracy "
            + _ms([r["action_accuracy"] for r in rows])
            + ", NLL "
            + _ms([r["nll"] for r in rows], "{:.1e}")
            + " nats per decision (the expert's choice is a deterministic function of the lattice; the"
            + " learned reward reproduces it with near certainty)."
        ),
        "",
        "Does the learned reward rank each feature as the environment's reward does? (Spearman's rho between",
        "feature and reward over the test lattices' nodes; learned: mean over seeds.)",
        "",
        "| feature | learned | environment | same sign in every seed |",
        "|---|---|---|---|",
    ]
    for f in ("risk", "collision", "lane", "rightmost", "speed"):
        if f"ranking/{f}/learned" in rows[0]:
            lines.append(
                f"| {f} | {_ms([r[f'ranking/{f}/learned'] for r in rows])} | "
                f"{rows[0][f'ranking/{f}/env']:.3f} | {all(r[f'ranking/{f}/agrees'] for r in rows)} |"
            )
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
