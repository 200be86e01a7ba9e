"""Benchmark the planner on real-size maps: forward + gradient of both objectives at T = 2048 on
Nav2's warehouse map (1674 x 1006 cells) and a generated 2048 x 2048 map, B = 1, 8-connected,
float32: the stored recursion against a memory budget (checkpoints), and the whole map against
windows around the demonstrations.

    python scripts/bench_large_map.py --map ../shared/nav2/maps/warehouse.yaml --json docs/results/bench_large_map.json
    python scripts/bench_large_map.py --quick      # T = 256, the warehouse only (minutes)
    git worktree add /tmp/before <commit>          # then, the compiled step against the eager code of <commit>:
    python scripts/bench_large_map.py --maps warehouse --horizon 1024 --objectives visitation --modes budget \
        --compile false true --baseline-src /tmp/before --json docs/results/bench_warehouse_compile.json

Every case runs in a fresh subprocess (peak resident memory above the process's baseline, glibc's
mmap threshold fixed so that freed tensors leave the resident set), one thread by default. The
demonstrations are expert paths across the map (deep_irl.data.worlds.map_expert), the reward a
fixed function of the map's features, the gradient taken with respect to the reward (no network).
Beside each time: the memory-traffic bound (every stored slice written and read once, the
visitation read and written each step, at the copy bandwidth measured in the same run) and the
exp bound of log space (2 A S T exps), from :mod:`bench_planner`'s ``machine_limits``.

Objectives: ``visitation`` (maxent_loss: log Z and its gradient D - D_E) and ``likelihood``
(deep_irl.planning.likelihood.finite_nll: the demonstrations' NLL and its gradient from one
forward pass). Modes: ``stored`` (memory_gb=null: every slice kept, the planner of before the
budget), ``budget`` (the planner's default memory budget, or --memory-gb) and ``windows`` (each
demonstration's bounding box grown by --margin cells, a batch of mixed sizes, the budget).
``--compile``: the planner's compile settings to run each case with (false, true, auto);
``--baseline-src DIR``: one more eager case per (map, objective, mode) run on the deep_irl package
found in DIR (e.g. a worktree of an earlier commit), in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from bench_planner import _peak_mb, _reset_peak, _rss_mb, machine_limits, worker_process  # noqa: E402


def load_map(case: dict):
    """(features (3, H, W), passable (H, W), resolution m) of the case's map."""
    from deep_irl.data.worlds.map_expert import map_feature_stack
    from deep_irl.io.ros_map import load_ros_map

    if case["map"] == "generated":
        from bench_planner import make_maps

        passable = make_maps(case["size"], 1, seed=1, obstacle_share=0.15)[0][0].numpy()
        from deep_irl.io.map_features import obstacle_distance

        d = obstacle_distance(passable, 0.05)
        feats = np.stack([passable.astype(np.float32), np.minimum(d, 1.5), np.minimum(2 * d, 2.0)])
        return feats.astype(np.float32), passable, 0.05
    ros = load_ros_map(case["map"])
    feats, passable = map_feature_stack(ros)
    return feats, passable, ros.resolution


def demonstrations(passable, feats, resolution, n: int, horizon: int, seed: int = 0):
    """``n`` expert paths of at most ``horizon`` states, long ones (a quarter to a half of T)."""
    from deep_irl.data.worlds.map_expert import expert_cost, sample_paths

    cost = expert_cost(feats)
    rng = np.random.default_rng(seed)
    span = horizon * resolution
    out = []
    while len(out) < n:
        (p,) = sample_paths(passable, cost, 1, resolution, rng, min_m=0.25 * span, max_m=0.45 * span)
        if len(p) <= horizon:
            out.append(p)
    return out


def run_case(case: dict) -> dict:
    """One case in this process: build the problem, then time one forward + gradient."""
    from deep_irl.data.windows import window_bounds
    from deep_irl.mdp import GridMDP, pad_maps
    from deep_irl.planning import Trajectories, maxent_loss
    from deep_irl.planning.likelihood import finite_nll

    torch.set_num_threads(case["threads"])
    feats, passable, res = load_map(case)
    T = case["horizon"]
    paths = demonstrations(passable, feats, res, case["demos"], T)
    reward_map = torch.from_numpy(-(1.0 + 2.0 * np.exp(-feats[1] / 0.3)).astype(np.float32))
    if case["mode"] == "windows":
        masks, rewards, cells = [], [], []
        for p in paths:
            r0, r1, c0, c1 = window_bounds(p, case["margin"], passable.shape)
            masks.append(torch.from_numpy(passable[r0 : r1 + 1, c0 : c1 + 1]))
            rewards.append(reward_map[r0 : r1 + 1, c0 : c1 + 1])
            cells.append(p - [r0, c0])
        mask, reward = pad_maps(masks), pad_maps(rewards, 0.0)
        batch = list(range(len(paths)))
    else:
        mask, reward = torch.from_numpy(passable).unsqueeze(0), reward_map.unsqueeze(0)
        cells, batch = paths, [0] * len(paths)
    W = mask.shape[-1]
    demos = Trajectories.from_lists([(c[:, 0] * W + c[:, 1]).tolist() for c in cells], batch)
    mdp = GridMDP(mask, 8)
    budget = None if case["mode"] == "stored" else case["memory_gb"]
    warmup = 0.0
    if case["compile"] is not False:
        # The compiler's warm-up, timed apart: both objectives on a 64 x 64 map at T = 64 compile
        # every kernel (a shorter horizon leaves the blocks' kernels out); no map size recompiles.
        t0 = time.perf_counter()
        small = GridMDP(torch.ones(1, 64, 64, dtype=torch.bool), 8)
        rs = -torch.ones(1, 64, 64, requires_grad=True)
        walk = Trajectories.from_lists([[0, 1, 2, 3, 67, 131]], [0])
        e = walk.visitation(small)
        maxent_loss(small, rs, e, walk.starts(small, 64), horizon=64, compile=True).backward()
        finite_nll(small, rs, walk, walk.weights(1), horizon=64, compile=True).backward()
        warmup = time.perf_counter() - t0
    base = _rss_mb()
    _reset_peak()
    t0 = time.perf_counter()
    r = reward.clone().requires_grad_(True)
    if case["objective"] == "visitation":
        expert = demos.visitation(mdp)
        loss = maxent_loss(
            mdp, r, expert, demos.starts(mdp, T), horizon=T, memory_gb=budget, compile=case["compile"]
        )
    else:
        w = demos.weights(mdp.batch_size) / mdp.batch_size
        loss = finite_nll(mdp, r, demos, w, horizon=T, memory_gb=budget, compile=case["compile"])
    loss.backward()
    seconds = time.perf_counter() - t0
    cells_planned = int(mask.numel())
    return {
        **case,
        "seconds": seconds,
        "compile_warmup_s": warmup,
        "peak_gib": (_peak_mb() - base) / 1024.0,
        "cells": cells_planned,
        "map_cells": int(passable.size),
        "loss": float(loss.detach()),
        "grad_abs_sum": float(r.grad.abs().sum()),
    }


def bounds(cells: int, horizon: int, limits: dict) -> dict:
    """Lower bounds of one forward + gradient (values + one visitation pass) on ``cells`` cells."""
    traffic = 4 * horizon * cells * 4 / limits["bandwidth_Bps"]
    exps = 2 * 9 * horizon * cells / limits["exp_per_s"]
    return {"traffic_bound_s": traffic, "exp_bound_s": exps}


def _worker(case: dict) -> dict:
    env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "65536", "OMP_NUM_THREADS": str(case["threads"])}
    if case.get("src"):
        env["PYTHONPATH"] = case["src"]
    res = worker_process(__file__, case, env)
    if res.returncode != 0:
        return {
            **case,
            "error": res.stderr.strip().splitlines()[-1] if res.stderr.strip() else f"exit {res.returncode}",
        }
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--map", default=os.path.join(os.path.dirname(HERE), "..", "shared", "nav2", "maps", "warehouse.yaml")
    )
    ap.add_argument("--horizon", type=int, default=2048)
    ap.add_argument("--size", type=int, default=2048, help="side of the generated map")
    ap.add_argument("--demos", type=int, default=4)
    ap.add_argument("--margin", type=int, default=64, help="windows: cells around each demonstration")
    ap.add_argument("--memory-gb", type=float, default=None, help="the budget (default: the planner's)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--modes", nargs="*", default=["stored", "budget", "windows"])
    ap.add_argument("--maps", nargs="*", default=["warehouse", "generated"])
    ap.add_argument("--objectives", nargs="*", default=["visitation", "likelihood"])
    ap.add_argument(
        "--compile",
        nargs="*",
        default=["false"],
        choices=["false", "true", "auto"],
        help="planner.compile values",
    )
    ap.add_argument(
        "--baseline-src", default=None, help="also run each case eager on the deep_irl found here"
    )
    ap.add_argument("--quick", action="store_true", help="T = 256, the warehouse only")
    ap.add_argument("--json", default=None)
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(run_case(json.loads(args.worker))))
        return {}
    from deep_irl.planning.checkpoints import DEFAULT_MEMORY_GB

    if args.quick:
        args.horizon, args.maps = 256, ["warehouse"]
    budget = DEFAULT_MEMORY_GB if args.memory_gb is None else args.memory_gb
    torch.set_num_threads(args.threads)
    limits = machine_limits()
    rows = []
    print(
        f"T = {args.horizon}, B = 1, 8-connected, float32, {args.threads} thread(s), budget {budget:g} GiB, "
        f"{args.demos} demonstrations, windows of margin {args.margin}; exp {limits['exp_per_s'] / 1e9:.2f} G/s, "
        f"copy {limits['bandwidth_Bps'] / 1e9:.1f} GB/s"
    )
    print(
        f"{'map':10s} {'objective':10s} {'mode':8s} {'code':9s} {'cells':>10s} {'time s':>8s} {'peak GiB':>9s} "
        f"{'traffic':>8s} {'exp':>8s}"
    )
    settings = {"false": False, "true": True, "auto": "auto"}
    codes = [(c, None) for c in args.compile] + (
        [("baseline", args.baseline_src)] if args.baseline_src else []
    )
    for name, objective, mode, (code, src) in (
        (n, o, m, c) for n in args.maps for o in args.objectives for m in args.modes for c in codes
    ):
        case = {
            "map": "generated" if name == "generated" else os.path.abspath(args.map),
            "name": name,
            "size": args.size,
            "horizon": args.horizon,
            "demos": args.demos,
            "margin": args.margin,
            "objective": objective,
            "mode": mode,
            "memory_gb": budget,
            "threads": args.threads,
            "compile": settings.get(code, False),
            "code": code if src is None else "baseline",
            "src": None if src is None else os.path.abspath(src),
        }
        row = _worker(case)
        if "error" in row:
            print(
                f"{name:10s} {objective:10s} {mode:8s} {case['code']:9s} failed: {row['error']}", flush=True
            )
            rows.append(row)
            continue
        row.update(bounds(row["cells"], args.horizon, limits))
        rows.append(row)
        print(
            f"{name:10s} {objective:10s} {mode:8s} {case['code']:9s} {row['cells']:10d} {row['seconds']:8.1f} "
            f"{row['peak_gib']:9.2f} {row['traffic_bound_s']:8.2f} {row['exp_bound_s']:8.2f}",
            flush=True,
        )
    ref: dict = {}
    for r in rows:  # each map's first row
        if "seconds" in r:
            ref.setdefault(r["name"], r["seconds"])
    for r in rows:
        if "seconds" in r and r["name"] in ref:
            r["time_over_first_row"] = r["seconds"] / ref[r["name"]]
    print("\ntime / the map's first row's (same run):")
    for r in rows:
        if "time_over_first_row" in r:
            print(
                f"  {r['name']:10s} {r['objective']:10s} {r['mode']:8s} {r['code']:9s} "
                f"{r['time_over_first_row']:.2f}x"
            )
    out = {"limits": limits, "rows": rows, "argv": sys.argv[1:]}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
