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
  measured in the same run (float32, same threads); measured / bound is printed;
* floor (``--floor``): the least a step of the partition form does, fused and compiled: per
  heading the sum over its primitives of E_i(s) z(end pose of i), one gather of all primitives
  per step on a flat padded layout (:func:`fused_gather`),
  x 2T steps (the backward and the forward pass), timed once per round beside each variant's
  forward and forward + gradient; each is printed as a ratio to it, the median of the per-round
  ratios (the VM's speed drifts over minutes).

    python scripts/bench_lattice.py                       # the default case
    python scripts/bench_lattice.py --n 64 --horizon 128 --variants eager compile --json out.json
    python scripts/bench_lattice.py --variants eager compile --floor --threads 1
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


def fused_gather(zf: torch.Tensor, wf: torch.Tensor, groups, Hp: int, Wp: int, m: int) -> torch.Tensor:
    """The least a lattice step does: per heading k, sum over its primitives i of
    w_i(s) z(end pose of i), on a flat padded layout per map (zf (B, K Hp Wp), headings one
    padded plane after another; wf (A, B, K Hp Wp) in the source poses' places), each heading's
    computed range one contiguous run of L = H Wp - 2m; one stacked (B, K, L) result (one output
    per kernel: per-heading in-place copies made inductor's loop 15x slower, measured)."""
    H = Hp - 2 * m
    L = H * Wp - 2 * m
    ys = []
    for k, group in enumerate(groups):
        base = (k * Hp + m) * Wp + m
        y = None
        for a, k_end, dr, dc in group:
            v = zf.narrow(-1, (k_end * Hp + m + dr) * Wp + m + dc, L) * wf[a].narrow(-1, base, L)
            y = v if y is None else y + v
        ys.append(y if y is not None else torch.zeros_like(zf.narrow(-1, base, L)))
    return torch.stack(ys, 1)


def lattice_floor(mdp, T: int):
    """The compiled fused gather of all primitives per step (module docstring): ``(run, warm-up
    seconds)``, ``run()`` doing the 2T steps (after one compiling call, the warm-up)."""
    from deep_irl.planning import compiled as ck

    K, H, W = mdp.state_shape
    m = mdp.margin
    Hp, Wp = H + 2 * m, W + 2 * m
    groups = tuple(
        tuple((a, k_end, dr, dc) for kk, a, _, k_end, dr, dc in mdp._moves if kk == k) for k in range(K)
    )
    g = torch.Generator().manual_seed(0)
    zf = torch.rand((mdp.batch_size, K * Hp * Wp), generator=g)
    wf = torch.rand((mdp.n_actions, mdp.batch_size, K * Hp * Wp), generator=g)
    fn = ck.compiled(fused_gather, ("bench-floor", groups))
    t0 = time.perf_counter()
    fn(zf, wf, groups, Hp, Wp, m)
    warm = time.perf_counter() - t0

    def run() -> None:
        for _ in range(2 * T):
            fn(zf, wf, groups, Hp, Wp, m)

    return run, warm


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
    from deep_irl.planning.partition import BLOCK

    torch.set_num_threads(args.threads)
    prims, mdp, reward, start = build(args.n, args.batch, args.headings)
    K, H, W = mdp.state_shape
    P = prims.max_per_heading
    T = args.horizon
    n_exp = 2 * P * args.batch * K * H * W * T
    rates = [exp_rate()]  # measured again after the cases: the bound uses the highest rate seen
    floor_run, floor_warm = lattice_floor(mdp, T) if args.floor else (None, 0.0)
    floor_ts: list[float] = []
    rows = []
    for variant in args.variants:
        compile_ = variant == "compile"
        method = "log" if variant == "log" else "auto"
        warm = 0.0
        if compile_:  # warm-up: compile every kernel once (values, visitations, per action), excluded
            t0 = time.perf_counter()
            r = reward.clone().requires_grad_(True)
            maxent_loss(mdp, r, torch.zeros_like(r), start, horizon=2 * BLOCK + 3, compile=True).backward()
            warm = time.perf_counter() - t0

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

        forward()
        fwd_grad()  # untimed: the first full-size calls fill the buffer pool (fresh pages fault in)
        # one round = the floor (with --floor), the forward, the forward + gradient, timed back to
        # back: this VM's speed drifts by up to 1.5x over minutes, so a ratio to the floor is the
        # median of the per-round ratios (as in bench_planner --floor)
        rounds: dict[str, list[float]] = {"floor": [], "forward": [], "fwd_grad": []}
        for _ in range(args.reps):
            if floor_run is not None:
                t0 = time.perf_counter()
                floor_run()
                rounds["floor"].append(time.perf_counter() - t0)
            for name, fn in (("forward", forward), ("fwd_grad", fwd_grad)):
                t0 = time.perf_counter()
                out = fn()
                rounds[name].append(time.perf_counter() - t0)
                assert torch.isfinite(out).all()
        times = {k: float(np.median(v)) for k, v in rounds.items() if v}
        floor_ts += rounds["floor"]
        rows.append(
            {
                "variant": variant,
                "method": forward.method,
                "forward_s": times["forward"],
                "fwd_grad_s": times["fwd_grad"],
                "grad_over_forward": times["fwd_grad"] / times["forward"],
                "warmup_s": warm,
                "rounds": rounds,
            }
        )
        if floor_run is not None:
            f = np.array(rounds["floor"])
            rows[-1]["floor_s"] = times["floor"]
            rows[-1]["forward_over_floor"] = float(np.median(np.array(rounds["forward"]) / f))
            rows[-1]["fwd_grad_over_floor"] = float(np.median(np.array(rounds["fwd_grad"]) / f))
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
        "floor": (
            {"floor_s": float(np.median(floor_ts)), "floor_warmup_s": floor_warm, "steps": 2 * T}
            if floor_run is not None
            else None
        ),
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
        "used before the partition form covered lattices); compile: the compiled lattice kernels "
        "(planner.compile=true, deep_irl.planning.lattice_kernels)",
    )
    ap.add_argument("--floor", action="store_true", help="time the compiled fused floor (module docstring)")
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
    if res["floor"] is not None:
        f = res["floor"]
        print(
            f"floor (compiled fused gather x {f['steps']} steps): {f['floor_s']:.3f} s (warm-up {f['floor_warmup_s']:.1f} s)"
        )
        print("| variant | forward / floor | fwd + grad / floor | warm-up s |")
        print("|---|---|---|---|")
        for r in res["rows"]:
            print(
                f"| {r['variant']} | {r['forward_over_floor']:.2f} | {r['fwd_grad_over_floor']:.2f} | {r['warmup_s']:.1f} |"
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
