"""Peak memory and time of the planned paths' hard value iteration (deep_irl.planning.greedy_paths)
with and without value checkpoints, each in a fresh process.

Case: an N x N map (default 512) with 5% random obstacles, a goal near one corner, a random cost,
one rollout of T steps (default 1024) from the other corner, float64 (as planned_paths plans).
The stored plan of value_iteration would keep 16 bytes per state and step (printed beside).

    python scripts/bench_greedy_paths.py --json docs/results/bench_greedy_paths.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time


def case(n: int, T: int, memory_gb: float | None) -> dict:
    import torch

    from deep_irl.mdp import GridMDP
    from deep_irl.planning import greedy_paths

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    passable = torch.rand(1, n, n, generator=g) > 0.05
    goals = torch.zeros_like(passable)
    goals[0, n - 2, n - 2] = True
    passable |= goals
    mdp = GridMDP(passable, 8, goals=goals)
    reward = -torch.rand(1, n, n, generator=g, dtype=torch.float64) - 0.1
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
    t0 = time.perf_counter()
    _, reached = greedy_paths(
        mdp,
        reward,
        torch.tensor([0]),
        torch.tensor([n + 1]),
        torch.tensor([T]),
        reach_goal=True,
        memory_gb=memory_gb,
    )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
    return {
        "n": n,
        "T": T,
        "memory_gb": memory_gb,
        "seconds": time.perf_counter() - t0,
        "peak_rss_mib": peak,
        "added_mib": peak - before,
        "stored_plan_mib": n * n * (T + 1) * 16 / 2**20,
        "reached": bool(reached[0]),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=512)
    ap.add_argument("--horizon", type=int, default=1024)
    ap.add_argument("--budgets", nargs="+", default=["0.05", "4"], help="memory_gb values ('null': keep all)")
    ap.add_argument("--json")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.case:
        print(json.dumps(case(**json.loads(args.case))))
        return
    rows = []
    for b in args.budgets:
        mem = None if b == "null" else float(b)
        spec = json.dumps({"n": args.n, "T": args.horizon, "memory_gb": mem})
        out = subprocess.run(
            [sys.executable, __file__, "--case", spec],
            env={**os.environ, "OMP_NUM_THREADS": "1"},
            capture_output=True,
            text=True,
            check=True,
        )
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"greedy_paths, {args.n} x {args.n} map, T = {args.horizon}, float64, one thread")
    print("| memory_gb | seconds | peak RSS MiB | added MiB | stored plan MiB | reached |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['memory_gb']} | {r['seconds']:.0f} | {r['peak_rss_mib']:.0f} | {r['added_mib']:.0f} | "
            f"{r['stored_plan_mib']:.0f} | {r['reached']} |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "load_average": os.getloadavg()}, f, indent=1)


if __name__ == "__main__":
    main()
