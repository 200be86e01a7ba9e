"""scripts/run_driver_seeds.py's targets, per (style, training seed), on cells made up here."""

from __future__ import annotations

import argparse
import json

import pytest

run_driver_seeds = pytest.importorskip("run_driver_seeds")


def cell(crash: float, lc: float, headways: list[float], per_episode: list[float]) -> dict:
    return {
        "crash_rate": crash,
        "lane_changes_per_km": lc,
        "headways": headways,
        "mean_headway": sum(headways) / len(headways),
        "episode_headways": per_episode,
    }


def write(out, kind, style, seed, density, args, res):
    path = run_driver_seeds.cell_path(out, kind, style, seed, density, args)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res))


def test_targets_per_seed_and_the_styles_order(tmp_path):
    args = argparse.Namespace(
        styles=["idm", "defensive"],
        seeds=[0, 1],
        densities=[1.5, 2.0],
        eval_seed=7,
        episodes=2,
        choice=None,
        collision_cost=None,
    )
    for d in args.densities:
        write(tmp_path, "speed_risk", "any", 0, d, args, cell(0.2, 3.0, [0.5, 0.6], [0.5, 0.6]))
        write(tmp_path, "driver", "idm", 0, d, args, cell(0.0, 2.0, [1.0, 1.2], [1.0, 1.2]))
        write(tmp_path, "driver", "defensive", 0, d, args, cell(0.0, 2.0, [3.0, 3.2], [3.0, 3.2]))
        for style, base in (("idm", 1.1), ("defensive", 3.1)):
            write(tmp_path, "bc", style, 0, d, args, cell(0.1, 1.0, [base + 1.0], [base + 1.0]))
            write(tmp_path, "bc", style, 1, d, args, cell(0.1, 1.0, [base + 1.0], [base + 1.0]))
            # seed 0 meets every target; seed 1 crashes, changes lane too often, and its idm
            # headway exceeds its defensive one (the drivers' order reversed)
            write(tmp_path, "learned", style, 0, d, args, cell(0.0, 2.2, [base, base + 0.05], [base]))
            bad = 4.0 if style == "idm" else 2.0
            write(tmp_path, "learned", style, 1, d, args, cell(0.2, 3.0, [bad], [bad]))
    s = run_driver_seeds.summarise(tmp_path, args)
    rows = {(r["style"], r["seed"]): r for r in s["rows"]}
    good, bad = rows["idm", 0], rows["idm", 1]
    assert good["ok_crash"] and good["ok_crash_hi"] and good["ok_w1"] and good["ok_lc"]
    assert not bad["ok_crash"] and not bad["ok_crash_hi"] and not bad["ok_lc"]  # 0.2 > 0.0 + 0.05, > BC's 0.1
    assert not bad["ok_w1"]  # W1 2.9 against BC's 1.0
    order = {o["seed"]: o for o in s["order"]}
    assert order[0]["clear"] and order[0]["ok"] and not order[1]["ok"]
    assert s["ok"] == {
        "ok_crash": False,
        "ok_crash_hi": False,
        "ok_w1": False,
        "ok_lc": False,
        "order": False,
    }
    text = run_driver_seeds.render(s, args)
    assert "| idm | 0 |" in text and "**no**" in text and "7..8" in text
