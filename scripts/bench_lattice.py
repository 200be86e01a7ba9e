"""Benchmark soft value iteration on a kinematic state lattice (StateLatticeMDP) against this
machine's exp throughput.

Case (defaults, the issue's): N x N maps (N = 128) with 8% random rectangular obstacles, 16
headings, 5 primitives per heading (straight, +-1 and +-2 heading turns, R = 1 m at 0.5 m cells),
B = 8 maps, finite horizon T = 256, a random state-action reward -(0.1 + U[0, 1)) per (pose,
primitive), start pose in the centre, float32.

* forward: ``soft_value_iteration`` + ``expected_visitation`` (values and state visitations);
* fwd + grad: ``maxent_loss(...).backward()`` (its gradient D - D_E comes from the forward pass);
* bound: the 2 x P x B x K x H x W x T exps that log space needs at least (one per Q-value in the
  backward recursion, one per policy entry in the forward pass), at the exp rate of ``torch.exp``
  measured in the same run (float32, same threads); measured / bound is printed.

    python scripts/bench_lattice.py                       # the default case
    python scripts/bench_lattice.py --n 64 --horizon 128 --variants eager compile --json out.json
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


def exp_rate(n: int = 1 << 18, reps: int = 200) -> float:
    """torch.exp throughput (exps per second), float32, into a preallocated output of a size that
    stays in cache (the best of ``reps``: the machine's exp rate, not its memory bandwidth)."""
    x = torch.rand(n) * -10
    out = torch.empty_like(x)
    torch.exp(x, out=out)
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        torch.exp(x, out=out)
        best = min(best, time.perf_counter() - t0)
    return n / best


def build(n: int, batch: int, headings: int, seed: int = 0):
    from bench_planner import make_maps

    from deep_irl.mdp import StateLatticeMDP, generate_primitives

    prims = generate_primitives(headings, 1.0, 0.5, turns=(1, 2))
    passable, _, _ = make_maps(n, batch, seed)
    mdp = StateLatticeMDP(passable, prims)
    rng = np.random.default_rng(seed)
    reward = -(
        0.1 + torch.from_numpy(rng.random((batch, mdp.n_actions, *mdp.state_shape)).astype(np.float32))
    )
    start = torch.zeros(batch, *mdp.state_shape)
    ok = mdp.state_mask[:, :, n // 2, n // 2]
    for b in range(batch):
        k = int(ok[b].nonzero()[0]) if bool(ok[b].any()) else 0
        start[b, k, n // 2, n // 2] = 1.0
    return prims, mdp, reward, start


def run(args) -> dict:
    from deep_irl.planning import expected_visitation, maxent_loss, soft_value_iteration

    torch.set_num_threads(args.threads)
    prims, mdp, reward, start = build(args.n, args.batch, args.headings)
    K, H, W = mdp.state_shape
    P = prims.max_per_heading
    T = args.horizon
    n_exp = 2 * P * args.batch * K * H * W * T
    rates = [exp_rate()]  # measured again after the cases: the bound uses the highest rate seen
    rows = []
    for variant in args.variants:
        compile_ = variant == "compile"
        method = "log" if variant == "log" else "auto"
        if compile_:  # warm-up: compile once per shape, excluded
            soft_value_iteration(mdp, reward, horizon=2, compile=True)

        def forward(compile_=compile_, method=method):
            plan = soft_value_iteration(mdp, reward, horizon=T, compile=compile_, method=method)
            forward.method = plan.method + (
                f" ({plan.fallback.maps.numel()} maps replanned: {plan.fallback.method})"
                if getattr(plan, "fallback", None) is not None
                else ""
            )
            return expected_visitation(plan, start)

        def fwd_grad(compile_=compile_, method=method):
            r = reward.clone().requires_grad_(True)
            loss = maxent_loss(mdp, r, torch.zeros_like(r), start, horizon=T, compile=compile_, method=method)
            loss.backward()
            return r.grad

        times = {}
        for name, fn in (("forward", forward), ("fwd_grad", fwd_grad)):
            ts = []
            for _ in range(args.reps):
                t0 = time.perf_counter()
                out = fn()
                ts.append(time.perf_counter() - t0)
            assert torch.isfinite(out).all()
            times[name] = float(np.median(ts))
        rows.append(
            {
                "variant": variant,
                "method": forward.method,
                "forward_s": times["forward"],
                "fwd_grad_s": times["fwd_grad"],
                "grad_over_forward": times["fwd_grad"] / times["forward"],
            }
        )
    rates.append(exp_rate())
    rate = max(rates)
    bound = n_exp / rate
    for row in rows:
        row["bound_s"] = bound
        row["forward_over_bound"] = row["forward_s"] / bound
    return {
        "case": {
            "N": args.n,
            "headings": K,
            "primitives_per_heading": P,
            "B": args.batch,
            "T": T,
            "states": K * H * W,
            "q_values_per_step": args.batch * mdp.n_actions * K * H * W,
        },
        "exp_per_s": rate,
        "exp_per_s_measured": rates,
        "exps_in_bound": n_exp,
        "threads": args.threads,
        "torch": torch.__version__,
        "load_average": os.getloadavg(),
        "rows": rows,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--headings", type=int, default=16)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--horizon", type=int, default=256)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument(
        "--variants",
        nargs="+",
        default=["eager"],
        choices=["eager", "log", "compile"],
        help="eager: the default planner (partition form); log: log space forced (the recursion "
        "used before the partition form covered lattices); compile: eager with torch.compile",
    )
    ap.add_argument("--json", help="write the result here")
    args = ap.parse_args(argv)
    res = run(args)
    c = res["case"]
    print(
        f"N={c['N']} K={c['headings']} P={c['primitives_per_heading']} B={c['B']} T={c['T']}: "
        f"{c['q_values_per_step']:,} Q-values per step; exp {res['exp_per_s'] / 1e9:.2f} G/s "
        f"({res['threads']} threads, load {res['load_average'][0]:.1f}); bound {res['rows'][0]['bound_s']:.3f} s"
    )
    print("| variant | method | forward s | fwd + grad s | grad / fwd | bound s | forward / bound |")
    print("|---|---|---|---|---|---|---|")
    for r in res["rows"]:
        print(
            f"| {r['variant']} | {r['method']} | {r['forward_s']:.3f} | {r['fwd_grad_s']:.3f} | {r['grad_over_forward']:.2f} | "
            f"{r['bound_s']:.3f} | {r['forward_over_bound']:.1f} |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
