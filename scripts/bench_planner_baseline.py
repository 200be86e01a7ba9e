"""The planner against an earlier revision of itself, in one run on one machine.

A ratio to the exp bound depends on how fast this machine's ``torch.exp`` is; a ratio to the old
code run beside the new one does not. This script extracts ``deep_irl/`` of a git revision (by
default the last commit before issue 11's planner work) into a temporary folder, and times the
forward pass (values + expected visitations, eager, float32) of that package and of the working
tree's, each in a fresh subprocess, interleaved (old, new, old, new, ...), on the acceptance's
map families at N=128 B=16 T=256, 8-connected, ``invalid="stay"``. It prints a table (minimum
over the rounds, and the exp bound measured in the same run) and writes JSON with ``--json``.

    python scripts/bench_planner_baseline.py --threads 1 --rounds 3 --json docs/results/bench_planner_baseline.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE_REV = "b461c7d^"  # the planner before issue 11 (plan types, move rule once, fused step)

WORKER = r"""
import json, sys, time
import numpy as np
import torch
case = json.loads(sys.argv[1])
torch.set_num_threads(case["threads"])
sys.path.insert(0, case["bench_maps_dir"])
from bench_maps_copy import benchmark_maps
from deep_irl.mdp import GridMDP
from deep_irl.planning import expected_visitation, soft_value_iteration
import inspect
old_form = "mdp" in inspect.signature(expected_visitation).parameters
n, batch = case["n"], case["batch"]
passable, reward, start = benchmark_maps(case["family"], n, batch)
mdp = GridMDP(passable, 8, invalid="stay")
def forward():
    with torch.no_grad():
        plan = soft_value_iteration(mdp, reward, horizon=2 * n)
        return plan, (expected_visitation(mdp, plan, start) if old_form else expected_visitation(plan, start))
forward(); forward()
ts = []
for _ in range(case["reps"]):
    t0 = time.perf_counter(); plan, D = forward(); ts.append(time.perf_counter() - t0)
fb = getattr(plan, "fallback", None)
if fb is None and isinstance(getattr(plan, "extras", None), dict) and "fallback" in plan.extras:
    replanned = int(plan.extras["fallback"][0].numel())  # the old plan: (failed maps, sub-plan)
else:
    replanned = int(fb.maps.numel()) if fb is not None else 0
print(json.dumps({"forward_s": min(ts), "method": plan.method, "mass": float(D.sum()), "replanned": replanned}))
"""


def extract(rev: str, into: Path) -> Path:
    """``deep_irl/`` of ``rev`` under ``into`` (no checkout, no worktree)."""
    blob = subprocess.run(
        ["git", "archive", "--format=tar", rev, "deep_irl"], cwd=ROOT, capture_output=True, check=True
    ).stdout
    with tarfile.open(fileobj=BytesIO(blob)) as tar:
        tar.extractall(into, filter="data")
    return into


def run(pkg_root: Path, case: dict) -> dict:
    env = {**os.environ, "PYTHONPATH": str(pkg_root), "OMP_NUM_THREADS": str(case["threads"])}
    res = subprocess.run(
        [sys.executable, "-c", WORKER, json.dumps(case)],
        capture_output=True,
        text=True,
        env=env,
        cwd=pkg_root,
    )
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default=BASELINE_REV, help="the baseline revision (git rev)")
    ap.add_argument("--families", nargs="*", default=["open", "obstacles", "scale3"])
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3, help="interleaved (old, new) rounds per family")
    ap.add_argument("--reps", type=int, default=2, help="timed calls per subprocess (after 2 warm-ups)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    sys.path.insert(0, str(ROOT / "scripts"))
    import torch
    from bench_planner import exp_bound_seconds, machine_limits

    torch.set_num_threads(args.threads)
    limits = machine_limits()
    rev = subprocess.run(
        ["git", "rev-parse", "--short", args.rev], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    bound = exp_bound_seconds(args.n, args.batch, 2 * args.n, limits)
    print(
        f"baseline {args.rev} ({rev}) vs working tree (HEAD {head}); N={args.n} B={args.batch} "
        f"T={2 * args.n}, {args.threads} thread(s), eager; exp {limits['exp_per_s'] / 1e9:.2f} G/s -> "
        f"exp bound {bound:.3f} s",
        flush=True,
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        old_root = extract(args.rev, Path(tmp) / "old")
        maps_dir = Path(tmp) / "maps"
        maps_dir.mkdir()
        (maps_dir / "bench_maps_copy.py").write_text((ROOT / "deep_irl/testing/bench_maps.py").read_text())
        for fam in args.families:
            case = dict(
                family=fam, n=args.n, batch=args.batch, threads=args.threads, reps=args.reps,
                bench_maps_dir=str(maps_dir),
            )  # fmt: skip
            old, new = [], []
            t0 = time.perf_counter()
            for _ in range(args.rounds):
                old.append(run(old_root, case))
                new.append(run(ROOT, case))
            o = min(old, key=lambda r: r["forward_s"])
            w = min(new, key=lambda r: r["forward_s"])
            row = {
                "family": fam,
                "old_s": o["forward_s"],
                "new_s": w["forward_s"],
                "speedup": o["forward_s"] / w["forward_s"],
                "old_over_bound": o["forward_s"] / bound,
                "new_over_bound": w["forward_s"] / bound,
                "old_method": o["method"],
                "new_method": w["method"],
                "old_replanned_maps": o["replanned"],
                "new_replanned_maps": w["replanned"],
                "mass_old": o["mass"],
                "mass_new": w["mass"],
                "old_all_s": [r["forward_s"] for r in old],
                "new_all_s": [r["forward_s"] for r in new],
                "wall_s": time.perf_counter() - t0,
            }
            rows.append(row)
            print(
                f"  {fam:10s} old {row['old_s']:.3f} s ({row['old_over_bound']:.2f}x bound, "
                f"{row['old_replanned_maps']} maps replanned)  new {row['new_s']:.3f} s "
                f"({row['new_over_bound']:.2f}x bound, {row['new_replanned_maps']} replanned)  "
                f"speed-up {row['speedup']:.2f}x",
                flush=True,
            )
    out = {
        "baseline_rev": args.rev,
        "baseline_commit": rev,
        "head": head,
        "n": args.n,
        "batch": args.batch,
        "horizon": 2 * args.n,
        "threads": args.threads,
        "rounds": args.rounds,
        "reps": args.reps,
        "torch": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "exp_per_s": limits["exp_per_s"],
        "exp_bound_s": bound,
        "rows": rows,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return out


if __name__ == "__main__":
    main()
