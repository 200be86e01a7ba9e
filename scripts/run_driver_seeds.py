"""Issue 26's acceptance, every training seed on its own, in traffic on evaluation seeds never used.

For each style and training seed: the shipped preset as a user trains it (``deep-irl-train
experiment=highway_drivers data.style=STYLE seed=K``, densities 0.6 and 1.0), then on the same
episodes (env seeds ``--eval-seed`` ..) at each density: the learned reward (the lattice planner),
behaviour cloning fitted on that run's training split, the style's own driver model, and the
planner with the untuned reward speed - risk. Checked per (style, seed), at the first density
(1.5) unless said:

* crash rate at most the driver's + 0.05, and at the higher density at most BC's (same seed);
* headway W1 (to the driver's headways, Wasserstein-1, scipy) at most 0.8x the better of BC's and
  speed - risk's;
* lane changes per km within 30% of the driver's;
* the learned rewards order the styles by mean headway as the drivers do, for each pair of styles
  whose drivers' mean headways differ by more than the spread (std) of their per-episode means.

    OMP_NUM_THREADS=1 python scripts/run_driver_seeds.py --workers 2      # 40 episodes a cell
    python scripts/run_driver_seeds.py --render                           # the table from the cells

Every cell (policy, style, seed, density) is a JSON file under ``<out>/cells`` and is reused; the
page section goes to ``<out>/driver_seeds_e<eval seed>_<learned cells>.md``, the summary beside it as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STYLES = ["idm", "aggressive", "defensive"]


def run_dir(out: Path, style: str, seed: int) -> Path:
    return out / "runs" / f"{style}_s{seed}"


def train(out: Path, style: str, seed: int, extra: list[str]) -> None:
    rd = run_dir(out, style, seed)
    if (rd / "checkpoints" / "last.safetensors").exists():
        return
    args = [
        "experiment=highway_drivers",
        f"data.style={style}",
        f"seed={seed}",
        f"hydra.run.dir={rd}",
        *extra,
    ]
    res = subprocess.run(
        [sys.executable, "-m", "deep_irl.app.train", *args],
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    if res.returncode != 0:
        raise RuntimeError(f"training {style} seed {seed} failed:\n{res.stderr[-3000:]}")


def learned_kind(args) -> str:
    """The learned cells' name: ``learned`` with the run's own driving settings, else the override."""
    temperature = getattr(args, "temperature", None)
    if args.choice is None and args.collision_cost is None and temperature is None:
        return "learned"
    kind = f"learned-{args.choice or 'own'}-c{'own' if args.collision_cost is None else args.collision_cost}"
    return kind if temperature is None else f"{kind}-t{temperature:g}"


def cell_path(out: Path, kind: str, style: str, seed: int, density: float, args) -> Path:
    return out / "cells" / f"{kind}_{style}_s{seed}_d{density}_e{args.eval_seed}x{args.episodes}.json"


def drive_cell(job) -> str:
    """Drive one cell in a worker process; writes its JSON (every episode's headways kept)."""
    out, kind, style, seed, density, eval_seed, episodes, choice, cost, temperature = job
    import torch

    torch.set_num_threads(1)
    from omegaconf import OmegaConf

    from deep_irl.envs.demos import style_settings
    from deep_irl.envs.drivers import DriverPolicy
    from deep_irl.envs.highway import DRIVER_FEATURE_NAMES
    from deep_irl.envs.policies import TTCPlanner
    from deep_irl.eval.driving import ClassifierPolicy, baseline_policy, drive_policy, reward_fn

    settings = style_settings(density)
    names = list(DRIVER_FEATURE_NAMES)
    rd = run_dir(Path(out), style, seed)
    if kind.startswith("learned"):
        from deep_irl.app.common import load_trained
        from deep_irl.app.evaluate import learned_driving

        model, run_cfg = load_trained(rd, len(names), feature_names=names)
        learned = learned_driving(
            OmegaConf.create({"choice": choice, "collision_cost": cost, "temperature": temperature}), run_cfg
        )
        policy = TTCPlanner(reward_fn(model), settings, **learned)
    elif kind == "bc":
        from deep_irl.app.common import load_splits
        from deep_irl.training.bc import train_classifier

        cfg = OmegaConf.load(rd / "config.yaml")
        policy = ClassifierPolicy(train_classifier(load_splits(cfg)[0], seed=int(cfg.seed)), settings)
    elif kind == "driver":
        policy = DriverPolicy(style)
    else:
        policy = baseline_policy(kind, settings, style, 0, feature_names=names)
    res = drive_policy(policy, episodes, seed=eval_seed, settings=settings)
    path = Path(out) / "cells" / f"{kind}_{style}_s{seed}_d{density}_e{eval_seed}x{episodes}.json"
    res["policy"] = {"kind": kind, **learned} if kind.startswith("learned") else kind
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(res))
    tmp.replace(path)
    return f"{kind} {style} s{seed} d{density}: crashes {res['crashes']}/{episodes}, {res['lane_changes_per_km']:.2f} lane changes/km, {res['wall_s']:.0f} s"


def load(out: Path, kind: str, style: str, seed: int, density: float, args) -> dict:
    return json.loads(cell_path(out, kind, style, seed, density, args).read_text())


def w1(a: dict, b: dict) -> float:
    from scipy.stats import wasserstein_distance

    return float(wasserstein_distance(a["headways"], b["headways"]))


def summarise(out: Path, args) -> dict:
    d0, d_hi = args.densities[0], args.densities[-1]
    rows, ok, learned = [], {}, learned_kind(args)
    sr = load(out, "speed_risk", "any", 0, d0, args)
    for style in args.styles:
        drv = load(out, "driver", style, 0, d0, args)
        for seed in args.seeds:
            le = load(out, learned, style, seed, d0, args)
            bc = load(out, "bc", style, seed, d0, args)
            row = {
                "style": style,
                "seed": seed,
                "crash": le["crash_rate"],
                "crash_driver": drv["crash_rate"],
                "crash_bc": bc["crash_rate"],
                "crash_speed_risk": sr["crash_rate"],
                "w1": w1(le, drv),
                "w1_bc": w1(bc, drv),
                "w1_speed_risk": w1(sr, drv),
                "lc": le["lane_changes_per_km"],
                "lc_driver": drv["lane_changes_per_km"],
                "lc_bc": bc["lane_changes_per_km"],
                "headway": le["mean_headway"],
                "headway_driver": drv["mean_headway"],
            }
            if d_hi != d0:
                row["crash_hi"] = load(out, learned, style, seed, d_hi, args)["crash_rate"]
                row["crash_hi_bc"] = load(out, "bc", style, seed, d_hi, args)["crash_rate"]
                row["crash_hi_driver"] = load(out, "driver", style, 0, d_hi, args)["crash_rate"]
            row["ok_crash"] = row["crash"] <= row["crash_driver"] + 0.05 + 1e-12
            row["ok_crash_hi"] = row.get("crash_hi", 0) <= row.get("crash_hi_bc", 1) + 1e-12
            row["ok_w1"] = row["w1"] <= 0.8 * min(row["w1_bc"], row["w1_speed_risk"])
            row["ok_lc"] = abs(row["lc"] - row["lc_driver"]) <= 0.3 * row["lc_driver"]
            rows.append(row)
    # the styles' order by mean headway, per training seed, where the drivers' difference is clear
    order = []
    for i, a in enumerate(args.styles):
        for b in args.styles[i + 1 :]:
            da, db = load(out, "driver", a, 0, d0, args), load(out, "driver", b, 0, d0, args)
            ea = [h for h in da["episode_headways"] if np.isfinite(h)]
            eb = [h for h in db["episode_headways"] if np.isfinite(h)]
            diff = da["mean_headway"] - db["mean_headway"]
            spread = float(max(np.std(ea), np.std(eb)))
            clear = bool(abs(diff) > spread)
            for seed in args.seeds:
                la = load(out, learned, a, seed, d0, args)["mean_headway"]
                lb = load(out, learned, b, seed, d0, args)["mean_headway"]
                order.append(
                    {
                        "pair": f"{a} vs {b}",
                        "seed": seed,
                        "driver_diff": diff,
                        "spread": spread,
                        "clear": clear,
                        "learned_diff": la - lb,
                        "ok": bool((not clear) or np.sign(la - lb) == np.sign(diff)),
                    }
                )
    for r in rows:
        r.update({k: bool(v) for k, v in r.items() if k.startswith("ok_")})
    ok = {k: all(r[k] for r in rows) for k in ("ok_crash", "ok_crash_hi", "ok_w1", "ok_lc")}
    ok["order"] = all(o["ok"] for o in order)
    return {
        "rows": rows,
        "order": order,
        "ok": ok,
        "densities": args.densities,
        "eval_seed": args.eval_seed,
        "episodes": args.episodes,
        "learned": learned,
    }


def render(summary: dict, args) -> str:
    d0, d_hi = summary["densities"][0], summary["densities"][-1]
    hi = d_hi != d0
    yes = {True: "yes", False: "**no**"}
    head = f"| style | seed | crash {d0}: learned / driver / BC / speed-risk |"
    head += f" crash {d_hi}: learned / BC / driver |" if hi else ""
    head += " headway W1: learned / BC / speed-risk | lane changes/km: learned / driver / BC |"
    head += (
        " mean headway: learned / driver | crash |" + (" crash hi |" if hi else "") + " W1 | lane changes |"
    )
    lines = [
        f"Evaluation seeds {args.eval_seed}..{args.eval_seed + args.episodes - 1} ({args.episodes} episodes a cell), "
        f"density {d0}" + (f" and {d_hi}" if hi else "") + f"; learned: `{summary['learned']}`. Made by "
        f"`OMP_NUM_THREADS=1 python scripts/run_driver_seeds.py --eval-seed {args.eval_seed} --episodes "
        f"{args.episodes} --densities {' '.join(map(str, summary['densities']))}"
        + (f" --choice {args.choice}" if args.choice else "")
        + (f" --collision-cost {args.collision_cost:g}" if args.collision_cost is not None else "")
        + (f" --temperature {args.temperature:g}" if getattr(args, "temperature", None) is not None else "")
        + " --workers 2`.",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
    ]
    for r in summary["rows"]:
        line = (
            f"| {r['style']} | {r['seed']} | {r['crash']:.3f} / {r['crash_driver']:.3f} / {r['crash_bc']:.3f} / "
            f"{r['crash_speed_risk']:.3f} |"
        )
        if hi:
            line += f" {r['crash_hi']:.3f} / {r['crash_hi_bc']:.3f} / {r['crash_hi_driver']:.3f} |"
        line += (
            f" {r['w1']:.3f} / {r['w1_bc']:.3f} / {r['w1_speed_risk']:.3f} | {r['lc']:.2f} / {r['lc_driver']:.2f} / "
            f"{r['lc_bc']:.2f} | {r['headway']:.2f} / {r['headway_driver']:.2f} | {yes[r['ok_crash']]} |"
        )
        line += f" {yes[r['ok_crash_hi']]} |" if hi else ""
        line += f" {yes[r['ok_w1']]} | {yes[r['ok_lc']]} |"
        lines.append(line)
    for style in args.styles:
        rs = [r for r in summary["rows"] if r["style"] == style]
        line = f"| {style} | mean | {np.mean([r['crash'] for r in rs]):.3f} |"
        line += f" {np.mean([r['crash_hi'] for r in rs]):.3f} |" if hi else ""
        line += (
            f" {np.mean([r['w1'] for r in rs]):.3f} | {np.mean([r['lc'] for r in rs]):.2f} | "
            f"{np.mean([r['headway'] for r in rs]):.2f} |" + " |" * (4 if hi else 3)
        )
        lines.append(line)
    lines += [
        "",
        "The styles' order by mean headway (learned, per seed), where the drivers' difference exceeds its "
        "spread (the larger std of the two drivers' per-episode mean headways):",
        "",
        "| pair | drivers' difference (s) | spread (s) | clear | seed | learned difference (s) | same order |",
        "|---|---|---|---|---|---|---|",
    ]
    for o in summary["order"]:
        lines.append(
            f"| {o['pair']} | {o['driver_diff']:+.2f} | {o['spread']:.2f} | {o['clear']} | {o['seed']} | "
            f"{o['learned_diff']:+.2f} | {yes[bool(o['ok'])] if o['clear'] else 'n/a'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--styles", nargs="*", default=STYLES)
    ap.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    ap.add_argument(
        "--densities",
        nargs="*",
        type=float,
        default=[1.5, 2.0],
        help="the first: the targets; the last: the higher",
    )
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument(
        "--eval-seed",
        type=int,
        default=300_000,
        help="first env seed (never used by the shipped data or docs before)",
    )
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--train", nargs="*", default=[], help="extra deep-irl-train overrides")
    ap.add_argument(
        "--choice", default=None, choices=["greedy", "sample"], help="override the runs' driving.choice"
    )
    ap.add_argument(
        "--collision-cost", type=float, default=None, help="override the runs' driving.collision_cost"
    )
    ap.add_argument(
        "--temperature", type=float, default=None, help="override the runs' driving.temperature (with sample)"
    )
    ap.add_argument("--out", default=str(ROOT / "outputs" / "driver_seeds"))
    ap.add_argument("--render", action="store_true", help="only summarise the cells driven so far")
    args = ap.parse_args(argv)
    out = Path(args.out)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    if not args.render:
        for style in args.styles:
            for seed in args.seeds:
                train(out, style, seed, args.train)
        jobs = []
        tail = (args.eval_seed, args.episodes, args.choice, args.collision_cost, args.temperature)
        for d in args.densities:
            jobs.append((str(out), "speed_risk", "any", 0, d, *tail))
            for style in args.styles:
                jobs.append((str(out), "driver", style, 0, d, *tail))
                for seed in args.seeds:
                    jobs += [(str(out), k, style, seed, d, *tail) for k in (learned_kind(args), "bc")]
        todo = [j for j in jobs if not cell_path(out, j[1], j[2], j[3], j[4], args).exists()]
        with ProcessPoolExecutor(max(1, args.workers)) as pool:
            for line in pool.map(drive_cell, todo):
                print(line, flush=True)
    summary = summarise(out, args)
    name = f"driver_seeds_e{args.eval_seed}_{summary['learned']}"
    (out / f"{name}.json").write_text(json.dumps(summary, indent=1))
    (out / f"{name}.md").write_text(render(summary, args))
    print(render(summary, args))
    print("targets met:", summary["ok"])


if __name__ == "__main__":
    main()
