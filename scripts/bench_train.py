"""Training-throughput benchmark: Deep MaxEnt IRL steps per second on generated grid maps.

One step = reward network forward (features -> reward), planner (soft value iteration +
expected visitations, inside ``maxent_loss``), gradient (D - D_E into the network by autograd)
and an optimiser step (Adam). Measured for 64 x 64 and 128 x 128 maps, batch 16, with
``cell_mlp`` (per-cell MLP) and ``conv`` (3 x 3 dilated context) reward networks; then one epoch
over a generated dataset (1,000 maps of 128 x 128 with 10,000 demonstrations by default) with
its time and peak memory.

    python scripts/bench_train.py                  # the full figures
    python scripts/bench_train.py --quick          # fewer steps, a 100-map epoch
    python scripts/bench_train.py --json out.json

Maps: 8-connected, 8% obstacles (deep_irl.testing.bench_maps), C = 4 random feature channels,
demonstrations are straight runs of N/4..N cells (right, down or diagonal) through passable
cells; each batch plans with its longest demonstration as horizon (each demonstration enters at
its own start step). float32, eager, this machine's CPU threads.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

import numpy as np
import torch

from deep_irl.mdp import GridMDP
from deep_irl.planning import Trajectories, maxent_loss
from deep_irl.rewards.nets import CellMLP, ConvReward
from deep_irl.testing.bench_maps import rectangles

C = 4


def make_dataset(n_maps: int, n: int, demos_per_map: int, seed: int = 0):
    """passable (M, N, N), features (M, C, N, N) float32, demos: per map a list of flat-index paths."""
    rng = np.random.default_rng(seed)
    passable = np.stack([rectangles(rng, n, 0.08) for _ in range(n_maps)])
    feats = rng.standard_normal((n_maps, C, n, n)).astype(np.float32)
    steps = np.array([(0, 1), (1, 0), (1, 1)])
    demos: list[list[np.ndarray]] = []
    for m in range(n_maps):
        out = []
        while len(out) < demos_per_map:
            dr, dc = steps[rng.integers(3)]
            L = int(rng.integers(n // 2, n + 1))
            r0 = int(rng.integers(0, n - dr * (L - 1)))
            c0 = int(rng.integers(0, n - dc * (L - 1)))
            k = np.arange(L)
            rr, cc = r0 + dr * k, c0 + dc * k
            ok = passable[m, rr, cc]
            if dr and dc:  # no corner cutting
                ok = ok & np.r_[True, passable[m, rr[1:], cc[:-1]] & passable[m, rr[:-1], cc[1:]]]
            run = np.flatnonzero(~ok)
            L_ok = int(run[0]) if len(run) else L  # keep the valid prefix
            if L_ok >= max(2, n // 4):
                out.append(rr[:L_ok] * n + cc[:L_ok])
        demos.append(out)
    return torch.from_numpy(passable), torch.from_numpy(feats), demos


def make_net(kind: str) -> torch.nn.Module:
    return CellMLP(C, hidden=32, depth=2) if kind == "cell_mlp" else ConvReward(C, hidden=32)


def train_step(net, opt, passable, feats, demo_lists) -> float:
    mdp = GridMDP(passable, 8)
    flat = [d for ds in demo_lists for d in ds]
    batch = [b for b, ds in enumerate(demo_lists) for _ in ds]
    demos = Trajectories.from_lists([d.tolist() for d in flat], batch=batch)
    T = int(demos.lengths.max())
    starts = demos.starts(mdp, T)
    expert = demos.visitation(mdp)
    opt.zero_grad(set_to_none=True)
    reward = net(feats)
    loss = maxent_loss(mdp, reward, expert, starts, horizon=T)
    loss.backward()
    opt.step()
    return float(loss.detach())


def steps_per_s(kind: str, n: int, batch: int, steps: int, demos_per_map: int) -> dict:
    passable, feats, demos = make_dataset(batch, n, demos_per_map, seed=n)
    net = make_net(kind)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    train_step(net, opt, passable, feats, demos)  # warm-up (allocator, stencil caches)
    t0 = time.perf_counter()
    for _ in range(steps):
        train_step(net, opt, passable, feats, demos)
    dt = (time.perf_counter() - t0) / steps
    return {
        "net": kind,
        "n": n,
        "batch": batch,
        "step_s": dt,
        "steps_per_s": 1 / dt,
        "maps_per_s": batch / dt,
    }


def epoch(kind: str, n_maps: int, n: int, n_demos: int, batch: int) -> dict:
    passable, feats, demos = make_dataset(n_maps, n, max(1, n_demos // n_maps), seed=1)
    net = make_net(kind)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    order = np.random.default_rng(0).permutation(n_maps)
    t0 = time.perf_counter()
    for i in range(0, n_maps, batch):
        idx = order[i : i + batch]
        train_step(net, opt, passable[idx], feats[idx], [demos[j] for j in idx])
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "net": kind,
        "maps": n_maps,
        "n": n,
        "demos": sum(len(d) for d in demos),
        "batch": batch,
        "epoch_s": dt,
        "maps_per_s": n_maps / dt,
        "peak_rss_mb": peak,
        "dataset_mb": (feats.numel() * 4 + passable.numel()) / 2**20,
        "rss_before_mb": rss0,
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 timed steps per case, a 100-map epoch")
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--epoch-maps", type=int, default=None)
    ap.add_argument("--epoch-demos", type=int, default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument("--epoch-only", action="store_true", help="only the epoch (no per-step cases)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (1 on a shared machine)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    steps = args.steps or (2 if args.quick else 5)
    maps = args.epoch_maps or (100 if args.quick else 1000)
    n_demos = args.epoch_demos or 10 * maps
    print(
        f"machine: {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads (eager)"
    )
    rows = []
    for n in () if args.epoch_only else (64, 128):
        for kind in ("cell_mlp", "conv"):
            r = steps_per_s(kind, n, 16, steps, demos_per_map=10)
            rows.append(r)
            print(
                f"  {kind:8s} {n}x{n} B=16: {r['step_s']:.3f} s/step, {r['steps_per_s']:.2f} steps/s, "
                f"{r['maps_per_s']:.1f} maps/s",
                flush=True,
            )
    ep = epoch("cell_mlp", maps, 128, n_demos, 16)
    print(
        f"  epoch: {ep['maps']} maps of 128x128, {ep['demos']} demonstrations, cell_mlp, batch 16: "
        f"{ep['epoch_s']:.1f} s ({ep['maps_per_s']:.1f} maps/s), peak RSS {ep['peak_rss_mb']:.0f} MB",
        flush=True,
    )
    print()
    print("| net | N | B | s/step | steps/s | maps/s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['net']} | {r['n']} | {r['batch']} | {r['step_s']:.3f} | {r['steps_per_s']:.2f} | {r['maps_per_s']:.1f} |"
        )
    out = {
        "machine": {"cores": os.cpu_count(), "torch": torch.__version__, "threads": torch.get_num_threads()},
        "steps": rows,
        "epoch": ep,
    }
    print(json.dumps(out))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == "__main__":
    main()
