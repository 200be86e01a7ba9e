"""Benchmark the planner: deep-irl's batched soft value iteration + visitations against a dense
baseline in the style of existing tabular MaxEnt code, on N x N 8-connected maps.

For every case (N, batch B, horizon T = 2N, variant) it reports the median time of the forward
pass (values + expected visitations) and of forward + MaxEnt gradient, the peak memory (one
forward and one forward + gradient, each in a fresh subprocess without warm-up, with glibc's
mmap threshold fixed so that freed tensors leave the resident set; peak RSS above the process's
baseline; eager variants), the planner's
iterations and the method it used, the speed-up over the dense baseline (measured in the same
run where it fits), the growth exponent in N, and the distance to this machine's limit: exp
throughput and memory bandwidth are measured in the same run, a lower bound on the time of each
case is computed from them (see ``bound_seconds``) and the ratio measured / bound is printed.

    python scripts/bench_planner.py                 # the full table (several minutes on 2 cores)
    python scripts/bench_planner.py --quick         # N = 16, 32 only
    python scripts/bench_planner.py --json out.json
    python scripts/bench_planner.py --acceptance    # the acceptance checks only (printed first in every run)
    python scripts/bench_planner.py --floor --threads 1 --json docs/results/bench_planner_floor.json
                                                    # the planner against the fused-stencil floor
    python scripts/bench_planner.py --grouping --threads 1 --reps 9 --json docs/results/bench_planner_grouping.json
                                                    # grouped compiled steps against one per call

Maps: reward -(0.1 + U[0, 1)) per cell, 8% of the cells covered by random rectangular
obstacles; invalid moves keep the agent in place (``invalid="stay"``), which is what the dense
baseline's (S, A, S) table encodes, so both compute the same plan (checked for each case).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))


def make_maps(
    n: int, batch: int, seed: int = 0, obstacle_share: float = 0.08
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """passable (B, N, N), reward (B, N, N) float32 and a start distribution (B, N, N)."""
    rng = np.random.default_rng(seed)
    passable = np.ones((batch, n, n), dtype=bool)
    for b in range(batch):
        covered = 0
        while covered < obstacle_share * n * n:
            h, w = rng.integers(1, max(2, n // 8) + 1, size=2)
            r, c = rng.integers(0, n - h + 1), rng.integers(0, n - w + 1)
            passable[b, r : r + h, c : c + w] = False
            covered = (~passable[b]).sum()
        passable[b, n // 2, n // 2] = True
    reward = -(0.1 + rng.random((batch, n, n))).astype(np.float32)
    start = np.zeros((batch, n, n), dtype=np.float32)
    start[:, n // 2, n // 2] = 1.0
    return torch.from_numpy(passable), torch.from_numpy(reward), torch.from_numpy(start)


def tabular_copy(grid):
    """The same maps as a :class:`~deep_irl.mdp.TabularMDP` (the gather/scatter path): each
    (map, cell, action)'s next cell from ``grid.successors_at``; impassable cells become states
    that only stay (no start mass reaches them)."""
    from deep_irl.mdp import TabularMDP

    B, S = grid.batch_size, grid.n_states
    batch = torch.arange(B).repeat_interleave(S)
    state = torch.arange(S).repeat(B)
    nxt, _ = grid.successors_at(batch, state)
    return TabularMDP(nxt[..., 0].view(B, S, grid.n_actions))


def _reset_peak() -> None:
    """Reset this process's peak RSS (VmHWM) so that the next reading covers only what follows."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


def _peak_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def run_case(case: dict) -> dict:
    """Time one case in this process (called in a fresh subprocess)."""
    from deep_irl.mdp import GridMDP
    from deep_irl.planning import expected_visitation, maxent_loss, soft_value_iteration

    n, batch, reps = case["n"], case["batch"], case["reps"]
    horizon = 2 * n
    if case.get("family"):
        from deep_irl.testing.bench_maps import benchmark_maps

        passable, reward, start = benchmark_maps(case["family"], n, batch)
    else:
        passable, reward, start = make_maps(n, batch, obstacle_share=case.get("obstacle_share", 0.08))
    out = {**case, "horizon": horizon}
    if case["variant"] == "dense":
        from deep_irl.testing.dense import dense_grid, mce_dense_baseline

        P = dense_grid(passable[0].numpy(), 8, "stay").P
        r = reward[0].double().numpy().reshape(-1)
        s0 = start[0].double().numpy().reshape(-1)
        base = _rss_mb()
        _reset_peak()
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            for _b in range(batch):  # the dense code plans one map at a time
                V, D = mce_dense_baseline(P, r, horizon, s0)
            times.append(time.perf_counter() - t0)
        # The dense code's gradient is D - D_E from the same occupancy pass: same time as forward.
        out.update(
            forward_s=float(np.median(times)),
            grad_s=float(np.median(times)),
            iterations=horizon,
            method="dense",
            peak_mb=_peak_mb() - base,
        )
        if case.get("dense_out"):
            np.save(case["dense_out"], D)
        return out

    torch.set_num_threads(case.get("threads", torch.get_num_threads()))
    mdp = GridMDP(passable, 8, invalid="stay")
    if case.get("mdp") == "tabular":
        mdp = tabular_copy(mdp)
        reward, start = reward.flatten(1), start.flatten(1)
    method = "log" if case["variant"].startswith("log") else "auto"
    compile_ = case["variant"].endswith("compile")
    kw = {"horizon": horizon, "method": method, "compile": compile_}
    expert = start * float(horizon)  # any expert visitation: the gradient's cost is the same

    def forward():
        with torch.no_grad():
            plan = soft_value_iteration(mdp, reward, **kw)
            return plan, expected_visitation(plan, start)

    def forward_grad():
        r = reward.clone().requires_grad_(True)
        loss, details = maxent_loss(mdp, r, expert, start, return_details=True, **kw)
        loss.backward()
        return details["plan"], r.grad

    if case.get("mode") == "memory":
        # One call in a fresh process, no warm-up; MALLOC_MMAP_THRESHOLD_ (set by the parent) makes
        # freed tensors go back to the OS, so resident memory tracks live tensors.
        base = _rss_mb()
        _reset_peak()
        (forward if case["call"] == "forward" else forward_grad)()
        return {**out, "peak_mb": _peak_mb() - base}

    if compile_:  # warm-up (compilation) measured separately
        t0 = time.perf_counter()
        forward()
        forward_grad()
        out["compile_warmup_s"] = time.perf_counter() - t0
    else:
        for _ in range(case.get("warmups", 2)):
            forward()  # two by default: measured at N = 64 B = 1, the first two took 0.11 s, later ones 0.07
    ft, gt = [], []
    plan = D = None
    for _ in range(reps):
        plan = D = None
        t0 = time.perf_counter()
        plan, D = forward()
        ft.append(time.perf_counter() - t0)
    method, iterations, mass = plan.method, plan.iterations, float(D[0].sum())
    fallback = ""
    fb = getattr(plan, "fallback", None)
    if fb is not None:
        fallback = f" ({fb.maps.numel()}/{batch} maps out of float32 range: {fb.method})"
    d0 = D[0].double().numpy().reshape(-1)
    plan = D = None
    for _ in range(reps if case.get("grad", True) else 0):
        t0 = time.perf_counter()
        forward_grad()
        gt.append(time.perf_counter() - t0)
    out.update(
        forward_s=float(np.median(ft)),
        grad_s=float(np.median(gt)) if gt else float("nan"),
        iterations=iterations,
        method=method + fallback,
        mass=mass,
    )
    if case.get("dense_out") and os.path.exists(case["dense_out"]):
        ref = np.load(case["dense_out"])
        out["max_abs_diff_vs_dense"] = float(np.abs(d0 - ref)[passable[0].numpy().reshape(-1)].max())
    return out


def _memory_run(case: dict) -> float:
    """Peak resident MB of one call in a fresh process (freed tensors go back to the OS)."""
    return float(_worker(case, {**os.environ, "MALLOC_MMAP_THRESHOLD_": "65536"})["peak_mb"])


def machine_limits() -> dict:
    """exp throughput (float32, all threads, on a cache-resident array) and copy bandwidth
    (read + write bytes per second on 512 MB arrays)."""
    x = torch.randn(2**18)
    y = torch.empty_like(x)
    torch.exp(x, out=y)
    # The best of 400 calls, not their mean: the machine's rate, which noise can only lower
    # (means of the same 400 calls varied from 0.62 to 0.83 G/s on an idle 2-core machine), so the
    # bound is the strictest the run measured. scripts/bench_lattice.py uses the same rule.
    best = float("inf")
    for _ in range(400):
        t0 = time.perf_counter()
        torch.exp(x, out=y)
        best = min(best, time.perf_counter() - t0)
    exp_rate = x.numel() / best
    a = torch.empty(2**27)
    b = torch.ones(2**27)
    a.copy_(b)
    t0 = time.perf_counter()
    for _ in range(5):
        a.copy_(b)
    bw = 5 * 2 * a.numel() * 4 / (time.perf_counter() - t0)
    return {"exp_per_s": exp_rate, "bandwidth_Bps": bw}


def bound_seconds(n: int, batch: int, method: str, limits: dict) -> tuple[float, str]:
    """A lower bound on the forward time of one case from the measured machine limits.

    Traffic: the forward pass must write the T stored value maps and read them back once
    (2 * T * B * S * 4 bytes; they do not fit in cache at these sizes), plus reading and writing
    the visitation map each step (another 2 * T * B * S * 4). Exp: log space evaluates one exp
    per (cell, action) in the backward recursion and again in the forward pass
    (2 * A * T * B * S); the partition form needs none per step. Bound = max(traffic, exp).
    """
    T, S, A = 2 * n, n * n, 9
    traffic = 4 * T * batch * S * 4 / limits["bandwidth_Bps"]
    exps = (2 * A * T * batch * S / limits["exp_per_s"]) if method == "log" else 0.0
    return max(traffic, exps), ("exp" if exps > traffic else "traffic")


def exp_bound_seconds(n: int, batch: int, horizon: int, limits: dict, n_actions: int = 9) -> float:
    """The exp bound of the acceptance checks: 2 A B S T exps (one per (cell, action) in the
    backward and in the forward pass of log space) at the exp rate measured in the same run."""
    return 2 * n_actions * batch * n * n * horizon / limits["exp_per_s"]


def worker_process(script: str, case: dict, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run ``script --worker <case as JSON>`` in a fresh process from the repository root (every
    benchmark case gets its own process: no warm caches, its own peak memory)."""
    return subprocess.run(
        [sys.executable, os.path.abspath(script), "--worker", json.dumps(case)],
        capture_output=True,
        text=True,
        cwd=os.path.dirname(HERE),
        env=env,
    )


def _worker(case: dict, env: dict | None = None) -> dict:
    res = worker_process(__file__, case, env)
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    return json.loads(res.stdout.strip().splitlines()[-1])


def acceptance_checks(limits: dict, reps: int, with_256: bool = True, threads: int | None = None) -> dict:
    """The issue's acceptance figures, in one run, eager (no torch.compile), each case in a fresh
    subprocess: forward time / exp bound and fwd+grad / fwd on the three families at N=128 B=16
    T=256, on the grid and on the same maps as a TabularMDP; forward / exp bound at N=256 B=16
    T=512; N=64 B=1 vs the dense baseline; N=256 B=16 T=512 peak memory."""
    from deep_irl.testing.bench_maps import FAMILIES

    def timed(label: str, n: int, **case) -> dict:
        """Each family's forward (and fwd+grad unless ``grad=False``) at N=n B=16 T=2n against
        the exp bound; one printed line per family."""
        rows, bound = {}, exp_bound_seconds(n, 16, 2 * n, limits)
        for fam in FAMILIES:
            row = _worker({"n": n, "batch": 16, "variant": "auto", "family": fam, "threads": threads, **case})
            row.update(exp_bound_s=bound, ratio=row["forward_s"] / bound)
            grad = ""
            if case.get("grad", True):
                row["grad_over_fwd"] = row["grad_s"] / row["forward_s"]
                grad = f"; fwd+grad {row['grad_s']:.3f} s = {row['grad_over_fwd']:.2f}x fwd (target <= 1.3x)"
            rows[fam] = row
            print(
                f"  {label} {fam:10s} forward {row['forward_s']:.3f} s = {row['ratio']:.2f}x the exp bound "
                f"({bound:.3f} s; target <= 2.5x){grad}; method {row['method']}",
                flush=True,
            )
        return rows

    print(f"acceptance (eager, {threads} threads): 8-connected, float32")
    out: dict = {"families": timed("N=128 B=16 T=256 grid", 128, reps=reps)}
    # the same maps on the lattice path (TabularMDP: gather / scatter)
    out["tabular"] = timed("N=128 B=16 T=256 TabularMDP", 128, reps=reps, mdp="tabular")
    if with_256:
        out["n256"] = timed("N=256 B=16 T=512 grid", 256, reps=1, warmups=1, grad=False)
    dense = _worker({"n": 64, "batch": 1, "variant": "dense", "reps": 1})
    fast = _worker({"n": 64, "batch": 1, "variant": "auto", "reps": max(reps, 9), "threads": threads})
    out["n64"] = {
        "dense_s": dense["forward_s"],
        "auto_s": fast["forward_s"],
        "speedup": dense["forward_s"] / fast["forward_s"],
    }
    print(
        f"  N=64 B=1 T=128: dense {dense['forward_s']:.3f} s, ours {fast['forward_s']:.4f} s: "
        f"{out['n64']['speedup']:.0f}x (target >= 300x)",
        flush=True,
    )
    if with_256:
        env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "65536"}
        case = {"n": 256, "batch": 16, "variant": "auto", "reps": 1, "mode": "memory", "threads": threads}
        peak = max(_worker({**case, "call": c}, env)["peak_mb"] for c in ("forward", "forward_grad"))
        out["n256_peak_mb"] = peak
        print(f"  N=256 B=16 T=512 peak {peak / 1024:.2f} GiB (target < 4 GiB)", flush=True)
    return out


def plain_stencil(zp, w, out, moves, Wp: int):
    """A 9- (5-) point stencil with one weight per move (a (A,) tensor, no per-cell weights):
    out = sum_a w_a z(s + m_a), one read of z and one write per cell, fused once compiled."""
    from deep_irl.planning.grid_kernels import region, shifted

    y = None
    for i, (dr, dc) in enumerate(moves):
        v = shifted(zp, Wp, dr, dc) * w[i]
        y = v if y is None else y + v
    region(out, Wp).copy_(y)


def floor_case(case: dict) -> dict:
    """One family at N, B, T = 2N in this process: the fused-stencil floors (9- and 5-point,
    compiled, 2T steps: what T value steps + T visitation steps cannot go below; ``floor9`` /
    ``floor5`` with per-cell weights per move as the partition form's steps read them, ``plain9``
    / ``plain5`` with one weight per move, the least any stencil step does) and the planner
    eager and compiled (values + visitations; forward + gradient compiled).

    Every variant is timed once per round, ``reps`` rounds, so each round's ratios compare runs
    made seconds apart: this VM's speed drifts by up to 1.5x over minutes, and timing one variant's
    repetitions after another's put that drift into the ratios. Times are medians over rounds;
    ratios (``ratios``) are medians of the per-round ratios."""
    from deep_irl.mdp import MOVES_4, MOVES_8, GridMDP
    from deep_irl.planning import compiled as ck
    from deep_irl.planning import expected_visitation, maxent_loss, soft_value_iteration
    from deep_irl.planning.grid_kernels import stencil_floor
    from deep_irl.testing.bench_maps import benchmark_maps

    torch.set_num_threads(case["threads"])
    n, batch, reps = case["n"], case["batch"], case["reps"]
    T = 2 * n
    passable, reward, start = benchmark_maps(case["family"], n, batch)
    out = {**case, "horizon": T}
    Wp = n + 2
    P = (n + 2) * Wp
    runs = {}
    kinds = (("floor9", MOVES_8, True), ("floor5", MOVES_4, True), ("plain9", MOVES_8, False))
    for name, moves, per_cell in kinds + (("plain5", MOVES_4, False),):
        E = torch.rand(len(moves), batch, P) if per_cell else torch.rand(len(moves)) / len(moves)
        a, b = (
            ck.offset_empty((batch, P), torch.float32, "cpu", zero=True),
            ck.offset_empty((batch, P), torch.float32, "cpu", zero=True),
        )
        a.uniform_()
        step = ck.compiled(stencil_floor if per_cell else plain_stencil, ("floor", moves))

        def run(step=step, E=E, a=a, b=b, moves=moves):
            x, y = a, b
            for _ in range(2 * T):
                step(x, E, y, moves, Wp)
                x, y = y, x

        t0 = time.perf_counter()
        run()
        out[f"{name}_warmup_s"] = time.perf_counter() - t0
        runs[name] = run
    mdp = GridMDP(passable, 8, invalid="stay")
    expert = start * float(T)

    def forward(compile_):
        with torch.no_grad():
            plan = soft_value_iteration(mdp, reward, horizon=T, compile=compile_)
            return expected_visitation(plan, start)

    def forward_grad(compile_):
        r = reward.clone().requires_grad_(True)
        maxent_loss(mdp, r, expert, start, horizon=T, compile=compile_).backward()

    forward(False)
    t0 = time.perf_counter()
    forward(True)
    forward_grad(True)
    out["compile_warmup_s"] = time.perf_counter() - t0
    forward(True)
    forward_grad(True)  # the first calls after compiling are slower (allocations): untimed
    runs["eager"] = lambda: forward(False)
    runs["compiled"] = lambda: forward(True)
    runs["compiled_grad"] = lambda: forward_grad(True)
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(reps):
        for name, fn in runs.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    for name, ts in times.items():
        out[f"{name}_s"] = float(np.median(ts))
    out["rounds"] = times

    def ratio(a: str, b: str) -> float:
        return float(np.median(np.divide(times[a], times[b])))

    out["ratios"] = {
        "compiled_over_floor9": ratio("compiled", "floor9"),
        "compiled_over_plain9": ratio("compiled", "plain9"),
        "eager_over_floor9": ratio("eager", "floor9"),
        "grad_over_fwd": ratio("compiled_grad", "compiled"),
    }
    d_eager, d_comp = forward(False), forward(True)
    with torch.no_grad():  # the float64 plan: how far each float32 result is from exact
        d64 = expected_visitation(soft_value_iteration(mdp, reward.double(), horizon=T), start.double())

    def rel(a, b) -> float:
        return float((a.double() - b.double()).abs().max() / b.double().abs().max())

    out["rel_diff_compiled_vs_eager"] = rel(d_comp, d_eager)
    out["rel_err_eager_vs_float64"] = rel(d_eager, d64)
    out["rel_err_compiled_vs_float64"] = rel(d_comp, d64)
    return out


def floor_checks(limits: dict, reps: int, threads: int) -> dict:
    """Issue 28's figures: at N=128 B=16 T=256, per family, the planner as a ratio to the fused
    9-point stencil floor of the same process (and to the exp bound); fwd+grad / fwd compiled.
    Ratios are medians of per-round ratios (:func:`floor_case`); times medians over rounds."""
    from deep_irl.testing.bench_maps import FAMILIES

    bound = exp_bound_seconds(128, 16, 256, limits)
    rows = {}
    print(f"floor ({threads} thread(s)): N=128 B=16 T=256, 8-connected, float32; exp bound {bound:.3f} s")
    print(
        f"  {'family':10s} {'plain9':>7s} {'plain5':>7s} {'floor9':>7s} {'floor5':>7s} {'eager':>7s} "
        f"{'compiled':>8s} {'/plain9':>7s} {'/floor9':>7s} "
        f"{'fwd+grad':>8s} {'/fwd':>5s} {'eager/floor9':>12s} {'warm-up':>7s} {'rel diff':>8s} "
        f"{'err eager':>9s} {'err comp':>9s}"
    )
    for fam in FAMILIES:
        r = _worker(
            {"mode": "floor", "n": 128, "batch": 16, "family": fam, "reps": reps, "threads": threads},
            {**os.environ, "OMP_NUM_THREADS": str(threads)},
        )
        q = r["ratios"]
        r.update(
            exp_bound_s=bound,
            compiled_over_floor=q["compiled_over_floor9"],
            compiled_over_plain=q["compiled_over_plain9"],
            eager_over_floor=q["eager_over_floor9"],
            grad_over_fwd=q["grad_over_fwd"],
            compiled_over_exp_bound=r["compiled_s"] / bound,
        )
        rows[fam] = r
        print(
            f"  {fam:10s} {r['plain9_s']:7.3f} {r['plain5_s']:7.3f} {r['floor9_s']:7.3f} {r['floor5_s']:7.3f} "
            f"{r['eager_s']:7.3f} {r['compiled_s']:8.3f} {r['compiled_over_plain']:7.2f} "
            f"{r['compiled_over_floor']:7.2f} {r['compiled_grad_s']:8.3f} {r['grad_over_fwd']:5.2f} "
            f"{r['eager_over_floor']:12.2f} {r['compile_warmup_s']:7.1f} {r['rel_diff_compiled_vs_eager']:8.1e} "
            f"{r['rel_err_eager_vs_float64']:9.1e} {r['rel_err_compiled_vs_float64']:9.1e}",
            flush=True,
        )
    return rows


def grouping_checks(reps: int) -> dict:
    """The compiled planner with a block's plain steps grouped GROUP to a call against one step
    per call, and eager, on the obstacle family at N = 32 and 64 (B = 16, T = 2N), in this
    process: medians over ``reps`` rounds, each round timing every variant once; ratios are
    medians of per-round ratios."""
    from deep_irl.mdp import GridMDP
    from deep_irl.planning import expected_visitation, soft_value_iteration
    from deep_irl.planning import grid_kernels as gk
    from deep_irl.testing.bench_maps import benchmark_maps

    group = gk.GROUP
    variants = {"eager": (False, group), "compiled_single": (True, 10**9), "compiled_grouped": (True, group)}
    rows = {}
    print(f"grouping: obstacles, B=16, T=2N, {torch.get_num_threads()} thread(s), {reps} rounds")
    try:
        for n in (32, 64):
            passable, reward, start = benchmark_maps("obstacles", n, 16)
            mdp = GridMDP(passable, 8, invalid="stay")

            def forward(compile_, mdp=mdp, reward=reward, start=start, T=2 * n):
                with torch.no_grad():
                    return expected_visitation(
                        soft_value_iteration(mdp, reward, horizon=T, compile=compile_), start
                    )

            for compile_, g in variants.values():  # compile, then one call untimed
                gk.GROUP = g
                forward(compile_)
                forward(compile_)
            times: dict[str, list[float]] = {k: [] for k in variants}
            for _ in range(reps):
                for k, (compile_, g) in variants.items():
                    gk.GROUP = g
                    t0 = time.perf_counter()
                    forward(compile_)
                    times[k].append(time.perf_counter() - t0)
            row = {f"{k}_s": float(np.median(v)) for k, v in times.items()}
            row["grouped_over_single"] = float(
                np.median(np.divide(times["compiled_grouped"], times["compiled_single"]))
            )
            row["eager_over_grouped"] = float(np.median(np.divide(times["eager"], times["compiled_grouped"])))
            rows[f"N={n}"] = row
            print(
                f"  N={n:3d} eager {row['eager_s']:.3f} s, one step per call {row['compiled_single_s']:.3f} s, "
                f"grouped {row['compiled_grouped_s']:.3f} s: grouped / single {row['grouped_over_single']:.2f}, "
                f"eager / grouped {row['eager_over_grouped']:.2f}",
                flush=True,
            )
    finally:
        gk.GROUP = group
    return rows


def growth_exponent(rows: list[dict], variant: str, batch: int) -> float | None:
    pts = [(r["n"], r["forward_s"]) for r in rows if r["variant"] == variant and r["batch"] == batch]
    pts = [p for p in pts if p[0] >= 32]
    if len(pts) < 2:
        return None
    x = np.log([p[0] for p in pts])
    y = np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 16, 32 only")
    ap.add_argument("--sizes", type=int, nargs="*", default=None)
    ap.add_argument("--batches", type=int, nargs="*", default=[1, 16])
    ap.add_argument("--variants", nargs="*", default=["auto", "log", "auto-compile"])
    ap.add_argument("--dense-max-n", type=int, default=64, help="largest N for the dense baseline")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--obstacle-share", type=float, default=0.08, help="share of cells under obstacles")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument(
        "--acceptance",
        action="store_true",
        help="only the acceptance checks: the three map families at N=128 B=16 T=256 against the exp "
        "bound, N=64 B=1 against the dense baseline, fwd+grad / fwd, N=256 B=16 T=512 peak memory",
    )
    ap.add_argument(
        "--floor",
        action="store_true",
        help="only the floor checks: the planner eager and compiled against a fused 9- and 5-point stencil",
    )
    ap.add_argument(
        "--grouping",
        action="store_true",
        help="only the grouped compiled steps against one step per call and eager (N = 32, 64)",
    )
    ap.add_argument("--skip-256", action="store_true", help="acceptance: leave out the N=256 memory case")
    ap.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads for the limits and every case (1 on a shared machine: a descheduled "
        "worker thread stalls every parallel op, which distorts the exp rate far more than the planner)",
    )
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        case = json.loads(args.worker)
        print(json.dumps(floor_case(case) if case.get("mode") == "floor" else run_case(case)))
        return {}

    sizes = args.sizes or ([16, 32] if args.quick else [16, 32, 64, 128, 256])
    if args.threads:
        torch.set_num_threads(args.threads)
    limits = machine_limits()
    print(
        f"machine: {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads; "
        f"exp {limits['exp_per_s'] / 1e9:.2f} G/s (float32), copy bandwidth {limits['bandwidth_Bps'] / 1e9:.1f} GB/s"
    )
    if args.grouping:
        out = {
            "machine": {"cores": os.cpu_count(), "torch": torch.__version__},
            "grouping": grouping_checks(args.reps),
        }
        out["argv"] = sys.argv[1:]
        if args.json:
            with open(args.json, "w") as f:
                json.dump(out, f, indent=2)
        return out
    if args.floor:
        out = {
            "machine": {"cores": os.cpu_count(), "torch": torch.__version__, **limits},
            "floor": floor_checks(limits, args.reps, torch.get_num_threads()),
            "argv": sys.argv[1:],
        }
        if args.json:
            with open(args.json, "w") as f:
                json.dump(out, f, indent=2)
        return out
    acceptance = acceptance_checks(
        limits, args.reps, with_256=not args.skip_256, threads=torch.get_num_threads()
    )
    if args.acceptance:
        out = {
            "machine": {"cores": os.cpu_count(), "torch": torch.__version__, **limits},
            "acceptance": acceptance,
        }
        if args.json:
            with open(args.json, "w") as f:
                json.dump(out, f, indent=2)
        return out
    rows = []
    tmp = os.path.join("/tmp", f"bench_dense_{os.getpid()}")
    for n in sizes:
        for batch in args.batches:
            variants = list(args.variants)
            dense_out = f"{tmp}_{n}.npy"
            if n <= args.dense_max_n and batch == 1:
                variants = ["dense"] + variants
            for variant in variants:
                if variant.endswith("compile") and n < 64:
                    continue  # compile pays off only on large maps
                reps = 1 if (variant == "dense" and n >= 64) or n >= 256 else args.reps
                case = {
                    "n": n,
                    "batch": batch,
                    "variant": variant,
                    "reps": reps,
                    "dense_out": dense_out if batch == 1 else None,
                    "obstacle_share": args.obstacle_share,
                }
                res = subprocess.run(
                    [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(case)],
                    capture_output=True,
                    text=True,
                    cwd=os.path.dirname(HERE),
                )
                if res.returncode != 0:
                    print(f"case {case} failed:\n{res.stderr[-2000:]}")
                    continue
                row = json.loads(res.stdout.strip().splitlines()[-1])
                if variant != "dense" and not variant.endswith("compile"):
                    row["peak_mb"] = max(
                        _memory_run({**case, "mode": "memory", "call": call})
                        for call in ("forward", "forward_grad")
                    )
                elif variant != "dense":
                    row["peak_mb"] = float("nan")  # measured on the eager variants
                if variant != "dense":
                    b, kind = bound_seconds(
                        n, batch, "log" if row["method"].startswith("log") else "partition", limits
                    )
                    row["bound_s"], row["bound_kind"] = b, kind
                    row["ratio_to_bound"] = row["forward_s"] / b
                rows.append(row)
                _print_row(row)
    # speed-ups against the dense baseline of the same N (B = 1; dense time scales with B)
    dense = {r["n"]: r["forward_s"] for r in rows if r["variant"] == "dense"}
    for r in rows:
        if r["variant"] != "dense" and r["n"] in dense:
            r["speedup_vs_dense"] = dense[r["n"]] * r["batch"] / r["forward_s"]
    exps = {
        f"{v}/B={b}": growth_exponent(rows, v, b) for v in args.variants + ["dense"] for b in args.batches
    }
    exps = {k: v for k, v in exps.items() if v is not None}
    _print_table(rows, exps)
    out = {
        "machine": {"cores": os.cpu_count(), "torch": torch.__version__, **limits},
        "acceptance": acceptance,
        "rows": rows,
        "growth_exponent": exps,
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


def _print_row(r: dict) -> None:
    extra = f" vs dense {r['max_abs_diff_vs_dense']:.1e}" if "max_abs_diff_vs_dense" in r else ""
    print(
        f"  N={r['n']:4d} B={r['batch']:2d} {r['variant']:13s} fwd {r['forward_s']:8.3f}s "
        f"fwd+grad {r['grad_s']:8.3f}s peak {r['peak_mb']:8.1f} MB method {r['method']}{extra}",
        flush=True,
    )


def _print_table(rows: list[dict], exps: dict) -> None:
    head = (
        "| N | B | T | variant | method | forward s | fwd+grad s | grad/fwd | peak MiB | iters "
        "| speed-up vs dense | bound s (kind) | measured/bound |"
    )
    print()
    print(head)
    print("|---" * (head.count("|") - 1) + "|")
    for r in rows:
        sp = f"{r['speedup_vs_dense']:.0f}x" if "speedup_vs_dense" in r else ""
        bd = f"{r['bound_s']:.3f} ({r['bound_kind']})" if "bound_s" in r else ""
        ratio = f"{r['ratio_to_bound']:.1f}" if "ratio_to_bound" in r else ""
        print(
            f"| {r['n']} | {r['batch']} | {r['horizon']} | {r['variant']} | {r['method']} | {r['forward_s']:.3f} | "
            f"{r['grad_s']:.3f} | {r['grad_s'] / r['forward_s']:.2f} | {r['peak_mb']:.0f} | {r['iterations']} | "
            f"{sp} | {bd} | {ratio} |"
        )
    print()
    print(
        "growth exponent of forward time in N (N >= 32; T = 2N, so the work grows like N^3): "
        + ", ".join(f"{k}: {v:.2f}" for k, v in exps.items())
    )


if __name__ == "__main__":
    main()
