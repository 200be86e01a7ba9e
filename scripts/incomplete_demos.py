"""Demonstrations cut short: train the default navigation experiment on recordings in which a share
of the demonstrations stops before its goal, and report whether the loss stays finite and how
held-out success degrades (docs/reliability.md has the table and the command).

    OMP_NUM_THREADS=1 python scripts/incomplete_demos.py --seeds 0 1 --jobs 2

For each share (none, 1 demonstration, 10%, 50% of the training and validation demonstrations;
the test maps stay intact so that every row is judged on the same held-out paths) the chosen
demonstrations are cut at a uniformly random cell before their goal, the file is written, and
``deep-irl-train`` runs on it with ``data.incomplete=truncate`` (the default: the likelihood of
each path up to where it stops) and ``data.incomplete=drop``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SHARES = (("none", 0.0), ("1 demo", 1), ("10%", 0.10), ("50%", 0.50))


def cut_dataset(src: str, share, seed: int, out: Path, split=(0.6, 0.2, 0.2), split_seed=0) -> int:
    """Write ``src`` with ``share`` (a count or a fraction) of its train+val demos cut short; returns how many."""
    from deep_irl.app.common import resolve_path
    from deep_irl.data import load_dataset

    ds = load_dataset(resolve_path(src))
    train, val, _test = ds.split_maps(list(split), split_seed)
    held_in = set(train) | set(val)
    pool = [j for j in range(len(ds)) if int(ds.traj_map[j]) in held_in and len(ds.trajectories[j]) >= 2]
    n = share if isinstance(share, int) else int(round(share * len(pool)))
    rng = np.random.default_rng(seed)
    for j in rng.choice(pool, size=n, replace=False) if n else []:
        L = len(ds.trajectories[j])
        k = int(rng.integers(1, L))  # keep cells 0..k-1: at least the start, never the goal
        ds.trajectories[j] = ds.trajectories[j][:k]
        if ds.actions is not None:
            ds.actions[j] = ds.actions[j][: max(k - 1, 0)]  # one action per move
    assert int(ds.incomplete().sum()) == n
    ds.save(out)
    return n


def one_run(args: tuple) -> dict:
    name, share, policy, seed, folder = args
    import deep_irl

    data = Path(folder) / f"nav_{name.replace(' ', '').replace('%', 'pct')}_s{seed}.npz"
    n_cut = cut_dataset("pkg://datasets/navigation.npz", share, seed, data)
    t0 = time.perf_counter()
    res = deep_irl.train(
        [
            f"data.path={data}",
            f"data.incomplete={policy}",
            f"seed={seed}",
            "trainer.threads=1",
            "logger.enabled=false",
        ],
        run_dir=Path(folder) / f"run_{data.stem}_{policy}",
    )
    losses = [row["loss"] for row in res.history]
    m = res.metrics
    return {
        "share": name,
        "policy": policy,
        "seed": seed,
        "cut_demos": n_cut,
        "train_demos": m["train_demos"],
        "loss_finite": all(math.isfinite(v) for v in losses),
        "final_loss": losses[-1],
        "val_nll": m.get("val/nll"),
        "test_nll": m.get("test/nll"),
        "test_success": m.get("test/success_rate"),
        "test_mhd_cells": m.get("test/mhd_cells"),
        "seconds": time.perf_counter() - t0,
    }


def table(rows: list[dict]) -> str:
    out = [
        "| cut short | data.incomplete | cut demos | train demos | loss finite | final loss | val NLL | test NLL | test success | test MHD (cells) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    keys = []
    for r in rows:
        if (r["share"], r["policy"]) not in keys:
            keys.append((r["share"], r["policy"]))
    for share, policy in keys:
        rs = [r for r in rows if r["share"] == share and r["policy"] == policy]

        def f(key, fmt="{:.3f}", rs=rs):
            vals = [r[key] for r in rs]
            mean, std = float(np.mean(vals)), float(np.std(vals))
            return fmt.format(mean) + (f" ± {fmt.format(std)}" if len(vals) > 1 and std > 0 else "")

        out.append(
            f"| {share} | {policy} | {f('cut_demos', '{:g}')} | {f('train_demos', '{:g}')} | "
            f"{'yes' if all(r['loss_finite'] for r in rs) else 'NO'} | {f('final_loss')} | {f('val_nll')} | "
            f"{f('test_nll')} | {f('test_success')} | {f('test_mhd_cells')} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default="docs/results/incomplete_demos.json")
    ap.add_argument("--table", metavar="JSON", help="only print the table of an earlier run's JSON")
    args = ap.parse_args()
    if args.table:
        print(table(json.loads(Path(args.table).read_text())))
        return
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with tempfile.TemporaryDirectory() as folder:
        work = [
            (name, share, policy, seed, folder)
            for name, share in SHARES
            for policy in (("truncate",) if name == "none" else ("truncate", "drop"))
            for seed in args.seeds
        ]
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(one_run, work))
    Path(args.out).write_text(json.dumps(rows, indent=2))
    print(table(rows))


if __name__ == "__main__":
    main()
