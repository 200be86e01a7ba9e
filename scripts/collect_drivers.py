"""Collect demonstrations of highway-env's driver models (and the VI expert) on the TTC lattice.

One dataset per style, ``<out>/highway_<style>.npz`` (deep_irl.envs.demos.collect_style; the
mapping from a driver's behaviour to meta-actions is deep_irl.envs.drivers.meta_action, docs in
docs/highway.md). Training seeds start at 0; evaluation seeds (100000, ...) are never collected
here. The ego's meta-actions track ``--target-speeds`` (default
deep_irl.envs.demos.DRIVER_TARGET_SPEEDS, 10/15/20/25/30 m/s, which experiment=highway_drivers
expects; recorded as meta.target_speeds). The defaults are the full protocol (67 episodes per
density x 3 densities = 201 per style):

    OMP_NUM_THREADS=1 python scripts/collect_drivers.py
    OMP_NUM_THREADS=1 python scripts/collect_drivers.py --episodes 10 --workers 1   # the shipped files
"""

from __future__ import annotations

import argparse
import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one(
    style: str,
    densities: list[float],
    episodes: int,
    seed: int,
    out: str,
    speeds: list[float],
    collisions: str,
    lane_changes: str,
) -> dict:
    from deep_irl.envs.demos import collect_style

    ds, summary = collect_style(
        style,
        densities,
        episodes,
        seed,
        progress=lambda m: print(m, flush=True),
        target_speeds=speeds,
        collisions=collisions,
        lane_changes=lane_changes,
    )
    ds.validate()
    path = Path(out) / f"highway_{style}.npz"
    ds.save(path)
    summary["output"] = str(path)
    summary["bytes"] = os.path.getsize(path)
    print(json.dumps(summary), flush=True)
    return summary


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--styles", nargs="*", default=["idm", "aggressive", "defensive", "vi"])
    ap.add_argument("--densities", nargs="*", type=float, default=[0.6, 1.0, 1.5])
    ap.add_argument("--episodes", type=int, default=67, help="episodes per density and style")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "data"))
    ap.add_argument("--workers", type=int, default=1)
    from deep_irl.envs.demos import DRIVER_COLLISIONS, DRIVER_LANE_CHANGES, DRIVER_TARGET_SPEEDS
    from deep_irl.envs.highway import COLLISION_RULES, LANE_CHANGE_RULES

    ap.add_argument(
        "--target-speeds",
        nargs="+",
        type=float,
        default=list(DRIVER_TARGET_SPEEDS),
        help="m/s, the ego's DiscreteMetaAction target speeds (the lattice's speed layers)",
    )
    ap.add_argument(
        "--collisions",
        choices=COLLISION_RULES,
        default=DRIVER_COLLISIONS,
        help="the lattices' collision rule (deep_irl.envs.highway.COLLISION_RULES)",
    )
    ap.add_argument(
        "--lane-changes",
        choices=LANE_CHANGE_RULES,
        default=DRIVER_LANE_CHANGES,
        help="the lattices' lane-change rule (deep_irl.envs.highway.LANE_CHANGE_RULES)",
    )
    args = ap.parse_args(argv)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    jobs = [
        (
            s,
            args.densities,
            args.episodes,
            args.seed,
            args.out,
            args.target_speeds,
            args.collisions,
            args.lane_changes,
        )
        for s in args.styles
    ]
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            summaries = list(pool.map(one, *zip(*jobs, strict=True)))
    else:
        summaries = [one(*j) for j in jobs]
    (Path(args.out) / "highway_drivers_summary.json").write_text(json.dumps(summaries, indent=2))


if __name__ == "__main__":
    main()
