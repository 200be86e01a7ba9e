"""Scale figures (docs/planner.md, "Scaling out"): training throughput for 1 vs 2 processes,
memory per map as maps grow, and the projected throughput on a GPU from the measured per-map cost.

Throughput: maps per second through planner + MaxEnt gradient + reward-network backward, for a
batch of navigation-like maps (N x N, 8-connected, goals, T = 2N), as one process with 1 and 2
threads and as 2 data-parallel processes (torch.distributed, gloo, 1 thread each, the batch's maps
split between them and gradients all-reduced, exactly what ``torchrun ... deep-irl-train`` does).

Memory: peak resident memory above the process baseline for one training step, per map, as N grows.

Projection (not a measurement): the bytes a step must move per map (4 passes over T value maps
of N^2 float32, as in bench_planner.py) give a traffic bound per map on the CPU (measured copy
bandwidth) and on a GPU (its nominal bandwidth). The projected GPU time per batch assumes the GPU
reaches the same fraction of its bound as the CPU did, but never beats the floor of eager kernel
launches (about ``KERNELS_PER_STEP`` kernels per planner step, two passes of T steps, ~5 us each).

    python scripts/bench_scale.py                # ~3 minutes on 2 cores
    python scripts/bench_scale.py --json docs/results/bench_scale.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
GPU_BANDWIDTH = {"H100 SXM (HBM3, 3.35 TB/s)": 3.35e12, "A100 40GB (1.55 TB/s)": 1.555e12}
KERNELS_PER_STEP = 85  # top-level aten ops of one log-space fused grid step (profiler: 80 values, 91 visits)
LAUNCH_S = 5e-6  # typical eager CUDA kernel launch latency


def make_problem(n: int, batch: int, seed: int = 0):
    """Maps with rectangular obstacles, a goal, one start each; features (B, 4, N, N)."""
    from deep_irl.mdp import GridMDP
    from deep_irl.planning import Trajectories

    rng = np.random.default_rng(seed)
    passable = np.ones((batch, n, n), dtype=bool)
    for b in range(batch):
        for _ in range(max(1, n // 8)):
            h, w = rng.integers(1, max(2, n // 6), size=2)
            r, c = rng.integers(0, n - h), rng.integers(0, n - w)
            passable[b, r : r + h, c : c + w] = False
    passable[:, 0, :] = True
    passable[:, :, 0] = True  # an L-shaped corridor keeps start and goal connected
    goals = np.zeros_like(passable)
    goals[:, 0, n - 1] = True
    passable[:, 0, n - 1] = True
    feats = torch.from_numpy(rng.random((batch, 4, n, n)).astype(np.float32))
    mdp = GridMDP(torch.from_numpy(passable), 8, goals=torch.from_numpy(goals))
    path = list(range(n))  # flat indices along the top row: (0, 0) .. (0, n-1)
    demos = Trajectories.from_lists([path] * batch, batch=list(range(batch)))
    return mdp, feats, demos


def train_steps(n: int, batch: int, steps: int, threads: int, share=slice(None), world=None) -> float:
    """Seconds per step (median) of maxent training steps on this process's share of maps."""
    from deep_irl.planning import maxent_loss
    from deep_irl.rewards import CellMLP

    torch.set_num_threads(threads)
    mdp, feats, demos = make_problem(n, batch)
    idx = torch.arange(batch)[share]
    mdp = mdp.select(idx)
    feats = feats[idx]
    from deep_irl.planning import Trajectories

    keep = torch.isin(demos.batch, idx)
    remap = torch.full((batch,), -1, dtype=torch.long)
    remap[idx] = torch.arange(len(idx))
    demos = Trajectories(remap[demos.batch[keep]], demos.states[keep], demos.lengths[keep])
    T = 2 * n
    demos.horizons = torch.full_like(demos.lengths, T)
    expert = demos.visitation(mdp)
    starts = demos.starts(mdp, T)
    torch.manual_seed(0)
    model = CellMLP(4, output="negative")
    if world is not None:
        from torch.nn.parallel import DistributedDataParallel

        model = DistributedDataParallel(model)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    times = []
    for _ in range(steps + 1):
        t0 = time.perf_counter()
        loss = maxent_loss(mdp, model(feats), expert, starts, horizon=T, reduction="mean", reach_goal=True)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return float(np.median(times[1:]))


def _ddp_worker(rank: int, world: int, n: int, batch: int, steps: int, init: str, out: str) -> None:
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    t = train_steps(n, batch, steps, threads=1, share=slice(rank, None, world), world=world)
    ts = [None] * world
    dist.all_gather_object(ts, t)
    if rank == 0:
        with open(out, "w") as f:
            json.dump({"seconds_per_step": max(ts)}, f)
    dist.barrier()  # no rank tears gloo down while another still talks to it
    dist.destroy_process_group()


def ddp_seconds(n: int, batch: int, steps: int, world: int = 2) -> float:
    import torch.multiprocessing as mp

    with tempfile.TemporaryDirectory() as d:
        init = f"file://{d}/init"
        out = os.path.join(d, "out.json")
        mp.spawn(_ddp_worker, args=(world, n, batch, steps, init, out), nprocs=world, join=True)
        with open(out) as f:
            return json.load(f)["seconds_per_step"]


def memory_case(n: int, batch: int) -> dict:
    """Run in a fresh subprocess: peak RSS of one training step above the baseline, per map."""
    code = (
        f"import json,sys; sys.path.insert(0, {HERE!r}); import bench_scale as b, torch;"
        f"torch.set_num_threads(1); b.make_problem({n}, {batch});"
        "f=open('/proc/self/clear_refs','w'); f.write('5'); f.close();"
        "base=[int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmRSS')][0];"
        f"t=b.train_steps({n}, {batch}, 1, 1);"
        "peak=[int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')][0];"
        "print(json.dumps({'peak_mb': (peak-base)/1024, 'seconds_per_step': t}))"
    )
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "MALLOC_MMAP_THRESHOLD_": "65536",
    }  # freed tensors leave the RSS
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    out = json.loads(res.stdout.strip().splitlines()[-1])
    return {
        "n": n,
        "batch": batch,
        "peak_mb": out["peak_mb"],
        "peak_mb_per_map": out["peak_mb"] / batch,
        "seconds_per_step": out["seconds_per_step"],
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=64, help="map size for the throughput figures")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--mem-sizes", type=int, nargs="*", default=[32, 64, 128, 256])
    ap.add_argument("--mem-batch", type=int, default=4)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    n, batch = args.n, args.batch
    print(f"throughput: {batch} maps of {n} x {n}, T = {2 * n}, planner + MaxEnt gradient + CellMLP backward")
    rows = []
    for label, fn in (
        ("1 process, 1 thread", lambda: train_steps(n, batch, args.steps, 1)),
        ("1 process, 2 threads", lambda: train_steps(n, batch, args.steps, 2)),
        ("2 processes (DDP, gloo), 1 thread each", lambda: ddp_seconds(n, batch, args.steps, 2)),
    ):
        t = fn()
        rows.append({"setup": label, "seconds_per_step": t, "maps_per_s": batch / t})
        print(f"  {label:42s} {t:7.3f} s/step  {batch / t:7.2f} maps/s", flush=True)
    mem = []
    print(f"memory: one training step, batch {args.mem_batch}, T = 2N")
    for m in args.mem_sizes:
        r = memory_case(m, args.mem_batch)
        mem.append(r)
        print(
            f"  N={m:4d}: peak {r['peak_mb']:8.1f} MB, {r['peak_mb_per_map']:7.1f} MB per map, {r['seconds_per_step']:.3f} s/step",
            flush=True,
        )
    from bench_planner import machine_limits  # the same copy-bandwidth measurement as the planner benchmark

    bw = machine_limits()["bandwidth_Bps"]
    best = min(rows, key=lambda r: r["seconds_per_step"])
    per_map_cpu = best["seconds_per_step"] / batch
    bytes_per_map = 4 * (2 * n) * n * n * 4  # 4 passes over T value maps of N^2 float32
    cpu_bound = bytes_per_map / bw
    projections = {}
    launch_floor = 2 * (2 * n) * KERNELS_PER_STEP * LAUNCH_S  # per batch, whatever its size
    for gpu, gbw in GPU_BANDWIDTH.items():
        gpu_bound = bytes_per_map / gbw
        per_batch = max(batch * per_map_cpu * gpu_bound / cpu_bound, launch_floor)
        projections[gpu] = {
            "bound_s_per_map": gpu_bound,
            "launch_floor_s_per_batch": launch_floor,
            "projected_maps_per_s": batch / per_batch,
            "projected_maps_per_s_batch_1024": 1024
            / max(1024 * per_map_cpu * gpu_bound / cpu_bound, launch_floor),
        }
    print(
        f"CPU copy bandwidth {bw / 1e9:.1f} GB/s; best CPU cost {per_map_cpu * 1e3:.1f} ms per map "
        f"({per_map_cpu / cpu_bound:.1f}x its traffic bound of {cpu_bound * 1e3:.2f} ms)"
    )
    for gpu, p in projections.items():
        print(
            f"  projected on {gpu}: {p['projected_maps_per_s']:.0f} maps/s at batch {batch}, "
            f"{p['projected_maps_per_s_batch_1024']:.0f} maps/s at batch 1024 (launch floor "
            f"{p['launch_floor_s_per_batch'] * 1e3:.1f} ms per batch)"
        )
    out = {
        "n": n,
        "batch": batch,
        "throughput": rows,
        "memory": mem,
        "cpu_bandwidth_Bps": bw,
        "per_map_cpu_s": per_map_cpu,
        "bytes_per_map": bytes_per_map,
        "projections": projections,
        "cores": os.cpu_count(),
        "torch": torch.__version__,
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == "__main__":
    main()
