"""The driver-style results (docs/highway_results.md): lattice IRL from highway-env's own drivers,
judged closed loop in traffic it was trained on (densities 0.6, 1.0) and never saw (1.5).

For each style (idm, aggressive, defensive, vi) and training seed: ``deep-irl-train
experiment=highway_drivers data.style=STYLE seed=S data.split_seed=S`` (densities 0.6 and 1.0
only), and behaviour cloning (deep_irl.training.bc) on the same training split. Then every policy
drives the same evaluation episodes (seeds 100000.., never collected) at each density:

* learned: the lattice planner with the learned reward (one per training seed);
* bc: the action classifier (one per training seed);
* speed_risk: the planner with the untuned reward speed - risk; caution: the planner with the
  safety-only reward - risk (how few crashes the lattice allows, at what speed); idle; random;
* expert: the style's own driver model (or the VI expert), whose decisions on the way are the
  expert's states for the action agreement of every other policy.

Measures per cell: crash rate, mean speed, lane changes per km, time-headway distribution
(Wasserstein-1 distance to the expert's, scipy), share of time per lane, action agreement on the
expert's states. The learned rewards' ranking of the styles: Spearman's rho between a feature
and the learned reward over the nodes of every expert's evaluation lattices.

    python scripts/run_driver_benchmark.py                         # the full protocol (100 episodes a cell)
    python scripts/run_driver_benchmark.py --episodes 5 5 10 --workers 2   # fewer episodes per density
    python scripts/run_driver_benchmark.py --render                # the doc from <out>/results/highway_drivers.json

Writes docs/highway_results.md and docs/results/highway_drivers.json (``--out`` elsewhere: the page
in <out>, the JSON in <out>/results). The page's hand-written reading of the numbers, everything
below ``NOTES_MARK``, is kept when the page is rendered again.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import textwrap
import time
from concurrent.futures import ProcessPoolExecutor
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STYLES = ["idm", "aggressive", "defensive", "vi"]
TRAIN_DENSITIES = [0.6, 1.0]
KEYS = ("crash_rate", "mean_speed", "lane_changes_per_km", "mean_headway")
PAGE = ROOT / "docs" / "highway_results.md"
NOTES_MARK = "<!-- Written by hand below this line; scripts/run_driver_benchmark.py keeps it. -->"


def sh(args: list[str]) -> None:
    res = subprocess.run(
        [sys.executable, "-m", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed:\n{res.stderr[-3000:]}")


def run_dir(args, style: str, seed: int) -> Path:
    return Path(args.runs_dir) / f"highway_drivers_{style}_s{seed}"


def train_split(style: str, seed: int):
    """The training part of a style's data, as deep-irl-train splits it (densities 0.6, 1.0)."""
    from deep_irl.app.common import resolve_path, select_densities
    from deep_irl.data import TTCLatticeDataset

    ds = TTCLatticeDataset.load(resolve_path(f"pkg://datasets/highway_{style}.npz"))
    return select_densities(ds, TRAIN_DENSITIES).split([0.6, 0.2, 0.2], seed=seed)[0]


@functools.cache
def bc_model(style: str, seed: int):
    """Behaviour cloning on the training split of (style, seed) (deterministic, so refitting in a
    worker gives the same classifier)."""
    from deep_irl.training.bc import train_classifier

    return train_classifier(train_split(style, seed), seed=seed)


def make_policy(kind: str, style: str, seed: int, settings, runs_dir: str):
    """A policy by kind (learned / bc / expert / speed_risk / idle / random)."""
    from deep_irl.envs.demos import RecordingExpert
    from deep_irl.envs.policies import TTCPlanner
    from deep_irl.eval.driving import baseline_policy, reward_fn

    if kind == "learned":
        from omegaconf import OmegaConf

        from deep_irl.app.common import load_trained
        from deep_irl.app.evaluate import learned_driving
        from deep_irl.envs.highway import DRIVER_FEATURE_NAMES

        model, run_cfg = load_trained(
            Path(runs_dir) / f"highway_drivers_{style}_s{seed}",
            len(DRIVER_FEATURE_NAMES),
            feature_names=list(DRIVER_FEATURE_NAMES),
        )
        learned = learned_driving(OmegaConf.create(preset_driving()), run_cfg)
        return TTCPlanner(reward_fn(model), settings, **learned), model
    if kind == "bc":
        from deep_irl.eval.driving import ClassifierPolicy

        return ClassifierPolicy(bc_model(style, seed), settings), None
    if kind == "expert":
        return RecordingExpert(style, settings), None
    return baseline_policy(kind, settings, style, seed), None


@functools.cache
def preset_driving() -> dict:
    """The preset's driving block (experiment=highway_drivers: choice, collision_cost, temperature): every
    learned cell is driven with it, whatever the run recorded, and keyed by it."""
    from omegaconf import OmegaConf

    from deep_irl.app.train import compose_config

    return OmegaConf.to_container(compose_config(["experiment=highway_drivers"]).driving)


def check_run_speeds(rd: Path) -> None:
    """A trained run in the runs dir must have been trained with the current target speeds and
    collision rule (the benchmark reuses runs it finds): refuse one from an earlier setting."""
    from omegaconf import OmegaConf

    from deep_irl.envs.demos import DRIVER_COLLISIONS, DRIVER_LANE_CHANGES, DRIVER_TARGET_SPEEDS

    cfg_path = rd / "config.yaml"
    if not cfg_path.exists():
        return
    data = OmegaConf.load(cfg_path).data
    have = data.get("target_speeds")
    if have is None or [float(v) for v in have] != list(DRIVER_TARGET_SPEEDS):
        raise SystemExit(
            f"{rd} was trained with data.target_speeds={have} (null: before the setting existed, "
            f"20/25/30 m/s), not {list(DRIVER_TARGET_SPEEDS)}: use a fresh --runs-dir"
        )
    if data.get("speed_labels") != "layer":
        raise SystemExit(
            f"{rd} was trained on speed decisions labelled by the threshold rule (before data.speed_labels), "
            "not by the lattice layer (docs/highway.md): use a fresh --runs-dir"
        )
    rules = (data.get("collisions") or "terminal", data.get("lane_changes") or "any")
    if rules != (DRIVER_COLLISIONS, DRIVER_LANE_CHANGES):
        raise SystemExit(
            f"{rd} was trained on lattices with collisions={rules[0]}, lane_changes={rules[1]}, not "
            f"{DRIVER_COLLISIONS}, {DRIVER_LANE_CHANGES}: use a fresh --runs-dir"
        )


CHUNK = 10  # episodes per cached job: a longer evaluation reuses, and an interrupted one resumes, its chunks


def cell_path(job: dict) -> Path:
    """Where a driven chunk is cached (a rerun with the same settings reads it instead of driving)."""
    style = job["style"] or "shared"
    from deep_irl.envs.demos import style_settings, target_speeds_of

    settings = style_settings(job["density"])
    speeds = "-".join(f"{v:g}" for v in target_speeds_of(settings.config))
    key = (
        f"d{job['density']}_{job['kind']}_{style}_s{job['seed']}_e{job['first']}+{job['count']}"
        f"_m{job['max_steps']}_v{speeds}_c{settings.collisions}_l{settings.lane_changes}"
    )
    if (
        job["kind"] == "learned"
    ):  # the preset's driving block (experiment=highway_drivers) is part of the cell
        d = preset_driving()
        t = d.get("temperature")
        temp = "" if t is None or float(t) == 1.0 else f"t{float(t):g}"
        key += f"_p{d['choice']}{float(d['collision_cost']):g}{temp}_labels-layer"
    return Path(job["runs_dir"]) / "cells" / f"{key}.pkl"


def cell_jobs(base: dict, episodes: int) -> list[dict]:
    """The chunks of one (density, policy) cell: episodes first .. first + count - 1 of the
    evaluation seeds, CHUNK at a time."""
    return [
        {**base, "first": first, "count": min(CHUNK, episodes - first)} for first in range(0, episodes, CHUNK)
    ]


def merge_cell(chunks: list[dict]) -> dict:
    """One cell's result from its chunks (in order): merged drive_policy() metrics, the cell's keys, and
    the expert's lattices and actions concatenated."""
    from deep_irl.eval.driving import merge_drives

    out = merge_drives([{**c, "seed": c["eval_seed"]} for c in chunks])
    job = {
        k: v
        for k, v in chunks[0].items()
        if k in ("density", "kind", "style", "seed", "runs_dir", "max_steps")
    }
    out.update(job)
    if job["kind"] == "expert":
        out["expert_lattices"] = [lat for c in chunks for lat in c["expert_lattices"]]
        out["expert_actions"] = [a for c in chunks for a in c["expert_actions"]]
    return out


def drive_job(job: dict) -> dict:
    """One chunk of a (density, policy) cell: drive_policy() metrics, plus the expert's lattices and
    actions (cached under <runs-dir>/cells)."""
    import pickle

    path = cell_path(job)
    if path.exists():
        return pickle.loads(path.read_bytes())
    out = _drive(job)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps(out))
    tmp.replace(path)
    return out


def _drive(job: dict) -> dict:
    import torch

    from deep_irl.envs.demos import EVAL_SEEDS_START, style_settings
    from deep_irl.eval.driving import drive_policy

    torch.set_num_threads(1)
    settings = style_settings(job["density"]).replace(max_steps=job["max_steps"])
    policy, _ = make_policy(job["kind"], job["style"], job["seed"], settings, job["runs_dir"])
    out = drive_policy(policy, job["count"], seed=EVAL_SEEDS_START + job["first"], settings=settings)
    out = {**out, "eval_seed": out["seed"], **job}  # job["seed"] is the training seed
    if job["kind"] == "expert":
        out["expert_lattices"] = policy.lattices
        out["expert_actions"] = policy.actions
    print(
        f"  density {job['density']} {job['kind']:10s} {job['style'] or '':10s} seed {job['seed']} "
        f"episodes {job['first']}-{job['first'] + job['count'] - 1}: "
        f"crash {out['crash_rate']:.2f} speed {out['mean_speed']:.1f} ({out['wall_s']:.0f} s)",
        flush=True,
    )
    return out


def agreement(kind: str, style: str, seed: int, lattices, actions, runs_dir: str) -> float:
    """Share of the expert's decisions (its own states) on which the policy takes the same action
    (deep_irl.eval.driving.agreement, what deep-irl-eval reports)."""
    from deep_irl.eval import driving

    model = classifier = None
    if kind == "bc":
        classifier = bc_model(style, seed)
    elif kind == "learned":
        from deep_irl.app.common import load_trained
        from deep_irl.envs.highway import DRIVER_FEATURE_NAMES

        model, _ = load_trained(
            Path(runs_dir) / f"highway_drivers_{style}_s{seed}",
            len(DRIVER_FEATURE_NAMES),
            feature_names=list(DRIVER_FEATURE_NAMES),
        )
    return driving.agreement(kind, lattices, actions, model=model, classifier=classifier)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--styles", nargs="*", default=STYLES)
    ap.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    ap.add_argument("--densities", nargs="*", type=float, default=[0.6, 1.0, 1.5])
    ap.add_argument("--episodes", nargs="*", type=int, default=[100], help="per density (one value: all)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--max-steps", type=int, default=None, help="cap on decisions per episode (quick looks)")
    ap.add_argument("--train", nargs="*", default=[], help="extra deep-irl-train overrides")
    ap.add_argument("--cached-only", action="store_true", help="build the doc from the cells driven so far")
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--runs-dir", default=str(ROOT / "outputs" / "benchmarks"))
    ap.add_argument(
        "--render", action="store_true", help="only rebuild the doc from <out>/results/highway_drivers.json"
    )
    ap.add_argument(
        "--before",
        default=None,
        help="a highway_drivers.json of an earlier run: the doc gets a before/after section against it",
    )
    ap.add_argument("--before-note", default=None, help="what else differs from --before (shown in the doc)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    before = json.loads(Path(args.before).read_text()) if args.before else None
    if args.render:
        (out / "highway_results.md").write_text(
            render(json.loads((out / "results" / "highway_drivers.json").read_text()), before)
        )
        return
    eps = dict(
        zip(
            args.densities,
            args.episodes * len(args.densities) if len(args.episodes) == 1 else args.episodes,
            strict=True,
        )
    )
    t0 = time.perf_counter()
    for style in args.styles:
        for seed in args.seeds:
            rd = run_dir(args, style, seed)
            check_run_speeds(rd)
            if not (rd / "metrics.json").exists() and not args.cached_only:
                sh(
                    [
                        "deep_irl.app.train",
                        "experiment=highway_drivers",
                        f"data.style={style}",
                        f"seed={seed}",
                        f"data.split_seed={seed}",
                        f"hydra.run.dir={rd}",
                        "trainer.threads=1",
                        *args.train,
                    ]
                )
            print(f"trained {style} seed {seed} ({time.perf_counter() - t0:.0f} s)", flush=True)
    cells = []
    for d in sorted(args.densities, reverse=True):  # the never-trained density first
        base = {"density": d, "runs_dir": args.runs_dir, "max_steps": args.max_steps}
        for style in args.styles:
            cells.append(cell_jobs({**base, "kind": "expert", "style": style, "seed": 0}, eps[d]))
        for kind in ("speed_risk", "caution", "idle", "random"):
            cells.append(cell_jobs({**base, "kind": kind, "style": None, "seed": 0}, eps[d]))
        for seed in args.seeds:  # seed-major: a run cut short still has every style's first seeds
            for style in args.styles:
                cells += [
                    cell_jobs({**base, "kind": k, "style": style, "seed": seed}, eps[d])
                    for k in ("learned", "bc")
                ]
    jobs = [j for c in cells for j in c]
    if args.cached_only:
        cells = [c for c in cells if all(cell_path(j).exists() for j in c)]
        print(f"{len(cells)} cells fully cached; the others are left out", flush=True)
        chunks = [drive_job(j) for c in cells for j in c]
    elif args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            chunks = list(pool.map(drive_job, jobs))
    else:
        chunks = [drive_job(j) for j in jobs]
    results, k = [], 0
    for c in cells:
        results.append(merge_cell(chunks[k : k + len(c)]))
        k += len(c)
    experts = {(r["style"], r["density"]): r for r in results if r["kind"] == "expert"}
    from deep_irl.eval.driving import against_expert

    rows = []
    for r in results:
        styles = [r["style"]] if r["style"] else args.styles  # shared baselines are compared to every expert
        for style in styles:
            if (style, r["density"]) not in experts:
                continue
            e = experts[(style, r["density"])]
            row = {
                k: v
                for k, v in r.items()
                if k not in ("expert_lattices", "expert_actions", "headways", "returns", "episode_lengths")
            }
            row["style"], row["shared"] = style, r["style"] is None
            # the measures deep-irl-eval reports (deep_irl.eval.driving.against_expert)
            own = {
                "policy": {"headways": list(r["headways"]), "lane_changes_per_km": r["lane_changes_per_km"]}
            }
            against_expert(own, e)
            row["headway_w1"], row["lane_change_gap"] = (
                own["policy"]["headway_w1"],
                own["policy"]["lane_change_gap"],
            )
            row["agreement"] = agreement(
                r["kind"], style, r["seed"], e["expert_lattices"], e["expert_actions"], args.runs_dir
            )
            rows.append(row)
    ranking = style_ranking(args, [lat for e in experts.values() for lat in e["expert_lattices"]])
    from deep_irl.envs.demos import style_settings, target_speeds_of

    doc = {
        "args": vars(args),
        "target_speeds": list(target_speeds_of(style_settings(1.0).config)),
        "collisions": style_settings(1.0).collisions,
        "lane_changes": style_settings(1.0).lane_changes,
        "episodes": {str(k): v for k, v in eps.items()},
        "rows": rows,
        "ranking": ranking,
        "wall_s": time.perf_counter() - t0,
    }
    (out / "results").mkdir(parents=True, exist_ok=True)
    (out / "results" / "highway_drivers.json").write_text(json.dumps(doc, indent=1))
    (out / "highway_results.md").write_text(render(doc, before))
    print(render(doc, before))


def style_ranking(args, lattices) -> dict:
    """Spearman's rho between each feature and each style's learned reward over the real nodes
    of the expert lattices (all styles and densities), per training seed."""
    from scipy.stats import spearmanr

    from deep_irl.app.common import load_trained
    from deep_irl.envs.highway import DRIVER_FEATURE_NAMES

    feats = np.concatenate([lat.features[: lat.n_real] for lat in lattices])
    names = list(DRIVER_FEATURE_NAMES)
    out: dict = {}
    for style in args.styles:
        for seed in args.seeds:
            if not (run_dir(args, style, seed) / "metrics.json").exists():
                continue
            model, _ = load_trained(run_dir(args, style, seed), len(names), feature_names=names)
            r = model.predict(feats.T[None].astype(np.float32))[0]
            for f in ("speed", "headway", "closing_speed", "lane_change", "risk", "rear_gap"):
                rho = float(spearmanr(feats[:, names.index(f)], r).statistic)
                out.setdefault(style, {}).setdefault(f, []).append(rho)
    return out


def _ms(xs, fmt="{:.2f}") -> str:
    v = np.asarray([x for x in xs if x is not None], dtype=float)
    if len(v) == 0:
        return "-"
    return f"{fmt.format(v.mean())} ± {fmt.format(v.std())}" if len(v) > 1 else fmt.format(v.mean())


POLICIES = [
    ("learned", "learned reward (IRL)"),
    ("bc", "behaviour cloning"),
    ("speed_risk", "speed - risk"),
    ("caution", "caution (- risk only)"),
    ("idle", "IDLE"),
    ("random", "random"),
    ("expert", "expert (driver model)"),
]


def cell(rows, style, density, kind):
    return [r for r in rows if r["style"] == style and r["density"] == density and r["kind"] == kind]


def render(doc: dict, before: dict | None = None) -> str:
    a, rows = doc["args"], doc["rows"]
    eps = doc["episodes"]
    cmd = "python scripts/run_driver_benchmark.py"
    if a["episodes"] != [100]:
        cmd += " --episodes " + " ".join(map(str, a["episodes"]))
    if a["workers"] > 1:
        cmd += f" --workers {a['workers']}"
    if a.get("train"):
        cmd += " --train " + " ".join(a["train"])
    runs = Path(a.get("runs_dir") or "")
    if runs.name and runs.name != "benchmarks":
        cmd += f" --runs-dir outputs/{runs.name}"
    if a.get("before"):  # as typed, or where benchmark JSONs live
        b = Path(a["before"])
        cmd += f" --before {b if not b.is_absolute() else Path('docs/results') / b.name}"
    if a.get("before_note"):
        cmd += ' --before-note "..."'
    cmd = "OMP_NUM_THREADS=1 " + cmd
    lines = [
        "# Highway: rewards learned from highway-env's own drivers, in traffic never seen",
        "",
        _para(
            f"Made by `{cmd}` (its last invocation {doc['wall_s'] / 60:.0f} min with {a['workers']} worker(s) on a "
            "2-core machine shared with other jobs; each cell is driven in chunks of "
            f"{CHUNK} episodes, and chunks driven by earlier invocations with the same settings are reused "
            "from `<runs-dir>/cells`); the data by "
            "`deep-irl-collect` (docs/highway.md). "
            + (
                f"Ego target speeds (the lattice's speed layers): {', '.join(f'{v:g}' for v in doc['target_speeds'])} m/s. "
                if doc.get("target_speeds")
                else ""
            )
            + (
                f"Collision nodes: {doc['collisions']}; lane changes: {doc.get('lane_changes', 'any')} "
                '(docs/highway.md, "Collision nodes", "Lane changes"). '
                if doc.get("collisions")
                else ""
            )
            + "Styles: highway-env's `IDMVehicle`, "
            "`AggressiveVehicle`, `DefensiveVehicle` driving the ego, and the lattice VI expert (`vi`). "
            "Trained on densities 0.6 and 1.0 (`experiment=highway_drivers`), "
            f"{len(a['seeds'])} training seeds (each its own split by episode); "
            "evaluated closed loop on highway-fast-v0 (simulation_frequency 15) at each density on the "
            "evaluation seeds 100000.. (never collected), "
            + ", ".join(f"{v} episodes at density {k}" for k, v in eps.items())
            + ". Learned and BC: mean ± std over training seeds; the other policies are driven once on the same episodes."
        ),
        "",
        _para(
            "Columns: crash rate; mean forward speed (m/s); lane changes per km (changes of the ego's lane id);"
            " W1 headway: Wasserstein-1 distance (s) between the policy's time-headway distribution and the"
            " expert's (headway to the leader in the ego's lane after every step, where one is within 100 m);"
            " lane share: share of steps in lanes 0/1/2 (0 left-most); agreement: share of the expert's own"
            " decisions (its states on these episodes) on which the policy picks the same meta-action."
        ),
        "",
    ]
    for style in a["styles"]:
        for d in a["densities"]:
            if not any(r["style"] == style and r["density"] == d for r in rows):
                continue
            lines += [
                f"## {style}, density {d}" + (" (never trained on)" if d not in TRAIN_DENSITIES else ""),
                "",
                "| policy | crash rate | mean speed | lane changes / km | W1 headway (s) | mean headway (s) | lane share 0/1/2 | agreement |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for kind, label in POLICIES:
                c = cell(rows, style, d, kind)
                if not c:
                    continue
                share = np.mean([r["lane_share"] for r in c], axis=0)
                lines.append(
                    f"| {label} | {_ms([r['crash_rate'] for r in c])} | {_ms([r['mean_speed'] for r in c], '{:.1f}')} | "
                    f"{_ms([r['lane_changes_per_km'] for r in c])} | {_ms([r['headway_w1'] for r in c])} | "
                    f"{_ms([r['mean_headway'] for r in c])} | {'/'.join(f'{x:.2f}' for x in share)} | "
                    f"{_ms([r['agreement'] for r in c])} |"
                )
            lines.append("")
    lines += targets(doc)
    lines += per_seed_lines(doc)
    if before is not None:
        lines += compare_lines(before, doc)
    lines += ranking_lines(doc)
    lines += kept_notes()
    return "\n".join(lines) + "\n"


def _para(text: str) -> str:
    """A paragraph of the page, wrapped at the docs' 100 characters."""
    return textwrap.fill(text, 100, break_long_words=False, break_on_hyphens=False)


def kept_notes() -> list[str]:
    """The reading of the numbers, written by hand after a run: everything below NOTES_MARK in the
    current docs/highway_results.md (kept across --render and new runs)."""
    text = PAGE.read_text() if PAGE.exists() else ""
    if NOTES_MARK not in text:
        return []
    return [NOTES_MARK, "", text.split(NOTES_MARK, 1)[1].strip()]


def targets(doc: dict) -> list[str]:
    a, rows = doc["args"], doc["rows"]
    d = max(a["densities"])
    lines = [
        f"## Targets at density {d} (never trained on)",
        "",
        "| style | crash: learned (per seed) ≤ expert + 0.05 | W1 headway: learned < BC and < speed-risk | lane changes/km closer to expert than BC and speed-risk | agreement ≥ 0.85 |",
        "|---|---|---|---|---|",
    ]
    for style in a["styles"]:
        m = {k: cell(rows, style, d, k) for k, _ in POLICIES}
        if not all(m[k] for k in ("learned", "bc", "speed_risk", "expert")):
            continue
        mean = lambda k, f, m=m: float(np.mean([r[f] for r in m[k]]))  # noqa: E731
        # exact: crashes over all episodes of the learned rewards' seeds, and the expert's
        crash = tuple(
            Fraction(sum(r["crashes"] for r in m[k]), sum(r["episodes"] for r in m[k]))
            for k in ("learned", "expert")
        )
        per_seed = "/".join(f"{r['crash_rate']:.2f}" for r in sorted(m["learned"], key=lambda r: r["seed"]))
        w = (mean("learned", "headway_w1"), mean("bc", "headway_w1"), mean("speed_risk", "headway_w1"))
        lc_e = mean("expert", "lane_changes_per_km")
        lc = tuple(abs(mean(k, "lane_changes_per_km") - lc_e) for k in ("learned", "bc", "speed_risk"))
        ag = mean("learned", "agreement")
        ok = lambda b: "met" if b else "**missed**"  # noqa: E731
        lines.append(
            f"| {style} | {ok(crash[0] <= crash[1] + Fraction(5, 100))}: {float(crash[0]):.3f} ({per_seed}) vs {float(crash[1]):.2f} | "
            f"{ok(w[0] < w[1] and w[0] < w[2])}: {w[0]:.2f} vs {w[1]:.2f} / {w[2]:.2f} | "
            f"{ok(lc[0] < lc[1] and lc[0] < lc[2])}: abs. diff. {lc[0]:.2f} vs {lc[1]:.2f} / {lc[2]:.2f} (expert {lc_e:.2f}) | "
            f"{ok(ag >= 0.85)}: {ag:.2f} |"
        )
    return lines + [""]


def _mean(runs: list[dict], key: str) -> str:
    return f"{np.mean([r[key] for r in runs]):.2f}" if runs else "-"


def _pair(learned: dict, bc: dict, key: str, seed: int | None = None) -> str:
    """ "learned / BC": one seed's figures, or (seed None) the means over seeds."""
    return " / ".join(
        _mean([r for s, r in runs.items() if seed is None or s == seed], key) for runs in (learned, bc)
    )


def per_seed_lines(doc: dict) -> list[str]:
    """Every training seed of the learned reward and of BC as its own row, per density, with the
    mean over seeds and the single-run references (driver, speed - risk) beside it: a user
    trains one seed."""
    a, rows = doc["args"], doc["rows"]
    lines = [
        "## Per training seed",
        "",
        _para(
            "Each training seed's learned reward and BC model on the same evaluation episodes as above; "
            "the mean row is the mean over seeds, with the driver's (expert's) and speed - risk's single run."
        ),
    ]
    for d in a["densities"]:
        lines += [
            "",
            f"### Density {d}" + (" (never trained on)" if d not in TRAIN_DENSITIES else ""),
            "",
            "| style | seed | crash: learned / BC | W1 headway: learned / BC | lane changes / km: learned / BC | agreement: learned / BC |",
            "|---|---|---|---|---|---|",
        ]
        for style in a["styles"]:
            learned = {r["seed"]: r for r in cell(rows, style, d, "learned")}
            bc = {r["seed"]: r for r in cell(rows, style, d, "bc")}
            if not learned:
                continue

            for seed in sorted(learned):
                lines.append(
                    f"| {style} | {seed} | {_pair(learned, bc, 'crash_rate', seed)} | "
                    f"{_pair(learned, bc, 'headway_w1', seed)} | {_pair(learned, bc, 'lane_changes_per_km', seed)} | "
                    f"{_pair(learned, bc, 'agreement', seed)} |"
                )
            drv, sr = cell(rows, style, d, "expert"), cell(rows, style, d, "speed_risk")
            lines.append(
                f"| {style} | **mean** | {_pair(learned, bc, 'crash_rate')} (driver {_mean(drv, 'crash_rate')}, "
                f"speed - risk {_mean(sr, 'crash_rate')}) | {_pair(learned, bc, 'headway_w1')} (speed - risk "
                f"{_mean(sr, 'headway_w1')}) | {_pair(learned, bc, 'lane_changes_per_km')} (driver "
                f"{_mean(drv, 'lane_changes_per_km')}) | {_pair(learned, bc, 'agreement')} |"
            )
    return lines + [""]


def compare_lines(before: dict, after: dict) -> list[str]:
    """Before -> after, per style, density and policy: the mean over training seeds of each
    measure, from two benchmark JSONs (the cells both hold)."""

    def mean(rows, style, d, kind, key):
        c = cell(rows, style, d, kind)
        v = [r[key] for r in c if r.get(key) is not None and np.isfinite(r[key])]
        return float(np.mean(v)) if v else float("nan")

    measures = [
        ("crash_rate", "crash", "{:.2f}"),
        ("mean_speed", "speed", "{:.1f}"),
        ("lane_changes_per_km", "lc/km", "{:.2f}"),
        ("headway_w1", "W1 hw", "{:.2f}"),
        ("mean_headway", "headway", "{:.2f}"),
        ("agreement", "agree", "{:.2f}"),
    ]
    changes = []
    speeds = (before.get("target_speeds", [20.0, 25.0, 30.0]), after.get("target_speeds"))
    if speeds[0] != speeds[1]:
        changes.append(f"target speeds {speeds[0]} → {speeds[1]} m/s")
    rules = (before.get("collisions", "terminal"), after.get("collisions", "terminal"))
    if rules[0] != rules[1]:
        changes.append(f"collision nodes {rules[0]} → {rules[1]}")
    lanes = (before.get("lane_changes", "any"), after.get("lane_changes", "any"))
    if lanes[0] != lanes[1]:
        changes.append(f"lane changes {lanes[0]} → {lanes[1]}")
    note = after["args"].get("before_note")
    lines = [
        "## Before / after: " + (", ".join(changes) or "the same settings"),
        "",
        _para(
            f"Before: {Path(before['args'].get('runs_dir', 'an earlier run')).name}; after: this run"
            + (f" ({note})" if note else "")
            + ". Both drove the evaluation seeds 100000.. (episodes per density: before "
            + ", ".join(f"{k}: {v}" for k, v in before.get("episodes", {}).items())
            + "; after "
            + ", ".join(f"{k}: {v}" for k, v in after.get("episodes", {}).items())
            + "). Each entry: before → after, mean over training seeds for learned and BC."
        ),
        "",
        "| style | density | policy | " + " | ".join(m[1] for m in measures) + " |",
        "|---|---|---|" + "---|" * len(measures),
    ]
    a = after["args"]
    for style in a["styles"]:
        for d in sorted(a["densities"], reverse=True):
            for kind, label in POLICIES:
                if not cell(after["rows"], style, d, kind) or not cell(before["rows"], style, d, kind):
                    continue
                vals = [
                    f"{fmt.format(mean(before['rows'], style, d, kind, k))} → "
                    f"{fmt.format(mean(after['rows'], style, d, kind, k))}"
                    for k, _, fmt in measures
                ]
                lines.append(f"| {style} | {d} | {label} | " + " | ".join(vals) + " |")
    return lines + [""]


def ranking_lines(doc: dict) -> list[str]:
    rk = doc["ranking"]
    feats = ["speed", "headway", "closing_speed", "lane_change", "risk", "rear_gap"]
    lines = [
        "## Do the learned rewards rank the styles?",
        "",
        _para(
            "Spearman's rho between a feature and the learned reward over the real nodes of every "
            "expert's evaluation lattices (all styles and densities pooled, the same nodes for every "
            "reward); mean ± std over training seeds. Read: a reward that weights speed higher has a "
            "larger rho(speed); one that wants shorter headways a smaller rho(headway)."
        ),
        "",
        "| style | " + " | ".join(feats) + " |",
        "|---|" + "---|" * len(feats),
    ]
    for style, r in rk.items():
        lines.append(f"| {style} | " + " | ".join(_ms(r[f]) for f in feats) + " |")
    if "aggressive" in rk and "defensive" in rk:
        sa, sd = np.mean(rk["aggressive"]["speed"]), np.mean(rk["defensive"]["speed"])
        ha, hd = np.mean(rk["aggressive"]["headway"]), np.mean(rk["defensive"]["headway"])
        lines += [
            "",
            _para(
                f"Aggressive vs defensive: rho(speed) {sa:.2f} vs {sd:.2f} "
                f"({'higher: as expected' if sa > sd else 'not higher: missed'}); rho(headway) {ha:.2f} vs {hd:.2f} "
                f"({'lower: as expected' if ha < hd else 'not lower: missed'})."
            ),
        ]
    return lines + [""]


if __name__ == "__main__":
    main()
