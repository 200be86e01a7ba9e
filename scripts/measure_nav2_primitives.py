"""Nav2's own sample primitive files against deep-irl's swept-cell rule, before and after issue 25.

For every ``output.json`` under ``nav2_smac_planner/lattice_primitives/sample_primitives/`` of a
ros-navigation/navigation2 checkout (a bare mirror is enough: the files are read with ``git
show``) and the copies in ``--shared`` (../shared/nav2/primitives/), it reports:

* whether the file reads under the rule before (consecutive poses at most one cell apart, swept
  cells = the cells of the poses) and now (:func:`deep_irl.mdp.read_primitives`);
* the number of primitives and of swept cells (summed over primitives) under both rules;
* on a map of single-cell obstacles (``--density``, 0.05 m cells) and on Nav2's depot map: the
  share of the (pose, primitive) pairs the pose-cell rule allowed whose path crosses a blocked
  cell (available before, not drivable);
* a least-cost plan on the depot map between two fixed points (Dijkstra over poses, uniform cell
  cost) and whether it is drivable: every cell each of its primitives' segments touches is free,
  checked with the dense reference's own rule (:func:`deep_irl.testing.lattice_dense.touched_cells`,
  which shares no code with the swept-cell rule).

    python scripts/measure_nav2_primitives.py            # writes docs/results/nav2_primitives.json
                                                         # and the table in docs/nav2.md
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from deep_irl.io import load_ros_map
from deep_irl.mdp import StateLatticeMDP
from deep_irl.mdp.primitives import PrimitiveError, parse_primitives, pose_cell
from deep_irl.planning.search import least_cost_pose_path, primitive_costs
from deep_irl.testing.lattice_dense import touched_cells

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = "nav2_smac_planner/lattice_primitives/sample_primitives/"
MARK_BEGIN = "<!-- nav2_primitives: begin (scripts/measure_nav2_primitives.py writes this table) -->"
MARK_END = "<!-- nav2_primitives: end -->"
# the depot map's open floor with its pillars: rows 30-199, cols 290-559 (13.5 x 8.5 m); a start
# (x, y, yaw) and a goal (x, y) in metres across it
CROP = (slice(30, 200), slice(290, 560))
START, GOAL = (15.5, 11.8, 0.0), (26.0, 7.8)


def git_show(repo: Path, path: str) -> bytes:
    return subprocess.run(
        ["git", "-C", str(repo), "show", f"HEAD:{path}"], capture_output=True, check=True
    ).stdout


def old_rule(doc: dict) -> tuple[bool, str, list[np.ndarray]]:
    """(reads, why not, pose cells per primitive) under the rule before: consecutive poses at most
    one cell apart; swept cells = the distinct cells of the poses."""
    res = float(doc["lattice_metadata"]["grid_resolution"])
    cells, why = [], ""
    for i, p in enumerate(doc["primitives"]):
        poses = np.asarray(p["poses"], dtype=np.float64)
        step = np.abs(np.diff(np.vstack([[0.0, 0.0], poses[:, :2]]), axis=0)).max()
        if step > res + 1e-9 and not why:
            why = f"primitive {i}: consecutive poses lie {step:.3g} m apart, more than one cell ({res:g} m)"
        dr, dc = pose_cell(poses[:, 0], poses[:, 1], res)
        c = np.unique(np.stack([dr, dc], 1), axis=0)
        cells.append(c)
    return not why, why, cells


def ok_map(passable: np.ndarray, cells: np.ndarray, m: int) -> np.ndarray:
    """(H, W): every cell (r + dr, c + dc) on the map and free."""
    H, W = passable.shape
    pp = np.pad(passable, m, constant_values=False)
    ok = passable.copy()
    for dr, dc in cells.tolist():
        ok &= pp[m + dr : m + dr + H, m + dc : m + dc + W]
    return ok


def crossing_share(passable: np.ndarray, ps, old_cells: list[np.ndarray]) -> dict:
    """Of the (pose, primitive) pairs the pose-cell rule allows, how many cross a blocked cell."""
    m = max(ps.margin, max(int(np.abs(c).max()) for c in old_cells)) + 1
    allowed = through = touching = 0
    for p in range(len(ps)):
        before = ok_map(passable, old_cells[p], m)
        allowed += int(before.sum())
        through += int((before & ~ok_map(passable, ps.trace[p], m)).sum())
        touching += int((before & ~ok_map(passable, ps.swept[p], m)).sum())
    return {
        "allowed_before": allowed,
        "path_through_blocked": through,  # the path's own cells (its trace) hold a blocked cell
        "touching_blocked": touching,  # a swept cell (touched, corners and edges included) is blocked
        "share_through": through / max(allowed, 1),
        "share_touching": touching / max(allowed, 1),
    }


def plan_depot(ps, depot_free: np.ndarray, origin: tuple[float, float], doc: dict) -> dict:
    """A least-cost plan across the depot's floor (:data:`CROP`), and whether every touched cell of
    it is free."""
    res = ps.grid_resolution
    H0 = depot_free.shape[0]
    col = lambda x: int(math.floor((x - origin[0]) / res)) - CROP[1].start  # noqa: E731
    row = lambda y: H0 - 1 - int(math.floor((y - origin[1]) / res)) - CROP[0].start  # noqa: E731
    passable = np.ascontiguousarray(depot_free[CROP])
    H, W = passable.shape
    k0 = int(np.argmin(np.abs(np.angle(np.exp(1j * (ps.heading_angles - START[2]))))))
    goal = np.zeros((H, W), dtype=bool)
    goal[row(GOAL[1]), col(GOAL[0])] = True
    t0 = time.perf_counter()
    mdp = StateLatticeMDP(torch.from_numpy(passable), ps, goal_cells=torch.from_numpy(goal))
    edge = primitive_costs(np.ones((H, W)), ps, np.ones(3))
    start = (k0 * H + row(START[1])) * W + col(START[0])
    if not bool(mdp.state_mask.reshape(-1)[start]):
        return {"planned": False, "why": "start pose is not a state"}
    res_path = least_cost_pose_path(mdp, 0, edge, start, mdp.terminal[0].numpy())
    if res_path is None:
        return {"planned": False, "why": "goal unreachable"}
    states, acts, cost = res_path
    steps = np.stack([states // (H * W), (states // W) % H, states % W], 1)
    touched = blocked = 0
    for (k, r, c), a in zip(steps[:-1].tolist(), acts.tolist(), strict=True):
        p = int(ps.table[k, a])
        for dr, dc in touched_cells(doc["primitives"][p]["poses"], res):
            touched += 1
            blocked += not (0 <= r + dr < H and 0 <= c + dc < W and passable[r + dr, c + dc])
    return {
        "planned": True,
        "primitives": len(acts),
        "length_m": float(sum(ps.primitives[int(ps.table[k, a])].trajectory_length for (k, _, _), a in zip(steps[:-1].tolist(), acts.tolist(), strict=True))),
        "touched_cells": touched,
        "blocked_touched_cells": blocked,
        "drivable": blocked == 0,
        "seconds": time.perf_counter() - t0,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--nav2", default="/work/.mirror/ros-navigation+navigation2/repo", help="a navigation2 git repo"
    )
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "nav2" / "primitives"))
    ap.add_argument("--density", type=float, default=0.02, help="single-cell obstacles per cell")
    ap.add_argument("--size", type=int, default=200, help="side of the single-cell obstacle map")
    ap.add_argument("--json", default=str(ROOT / "docs" / "results" / "nav2_primitives.json"))
    ap.add_argument(
        "--doc", default=str(ROOT / "docs" / "nav2.md"), help="page whose table to rewrite ('' for none)"
    )
    ap.add_argument(
        "--table-only", action="store_true", help="rewrite the page's table from --json, measure nothing"
    )
    args = ap.parse_args(argv)
    if args.table_only:
        write_table(args.doc, markdown(json.loads(Path(args.json).read_text())["files"]))
        return
    repo = Path(args.nav2)
    names = subprocess.run(
        ["git", "-C", str(repo), "ls-tree", "-r", "--name-only", "HEAD"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    files = {n[len(SAMPLES) :].removesuffix("/output.json"): git_show(repo, n) for n in names if n.startswith(SAMPLES) and n.endswith("output.json")}  # fmt: skip
    for f in sorted(Path(args.shared).glob("*.json")) if Path(args.shared).is_dir() else []:
        files[f"shared/{f.name}"] = f.read_bytes()
    rng = np.random.default_rng(0)
    dots = rng.random((args.size, args.size)) >= args.density
    with tempfile.TemporaryDirectory() as tmp:
        for f in ("depot.yaml", "depot.pgm"):
            (Path(tmp) / f).write_bytes(git_show(repo, f"nav2_bringup/maps/{f}"))
        depot = load_ros_map(Path(tmp) / "depot.yaml")
    depot_free = depot.passable()
    rows = []
    for name, raw in sorted(files.items()):
        doc = json.loads(raw)
        reads_before, why_before, old_cells = old_rule(doc)
        row = {"file": name, "reads_before": reads_before, "why_not_before": why_before}
        try:
            ps = parse_primitives(doc, name)
        except PrimitiveError as e:
            row.update(reads_after=False, why_not_after=str(e))
            rows.append(row)
            print(f"{name}: refused: {e}", flush=True)
            continue
        row.update(
            reads_after=True,
            motion_model=ps.motion_model,
            turning_radius_m=ps.turning_radius,
            headings=ps.n_headings,
            primitives=len(ps),
            max_pose_spacing_m=float(max(np.abs(np.diff(np.vstack([[0, 0], p.poses[:, :2]]), axis=0)).max() for p in ps.primitives)),
            swept_cells_before=int(sum(len(c) for c in old_cells)),
            swept_cells_after=int(sum(len(s) for s in ps.swept)),
            single_cell_obstacles=crossing_share(dots, ps, old_cells),
            depot=crossing_share(depot_free, ps, old_cells),
            plan=plan_depot(ps, depot_free, tuple(depot.origin_xy), doc),
        )  # fmt: skip
        if reads_before:  # the plan the pose-cell rule made, judged by the touched cells
            old = copy.copy(ps)
            old.swept = old_cells
            row["plan_before"] = plan_depot(old, depot_free, tuple(depot.origin_xy), doc)
        rows.append(row)
        print(json.dumps(row), flush=True)
    out = {
        "command": "python scripts/measure_nav2_primitives.py",
        "nav2_commit": subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip(),
        "single_cell_obstacle_map": {"size": args.size, "density": args.density, "seed": 0, "resolution_m": 0.05},
        "depot_map": {"shape": list(depot.shape), "plan_window_rows_cols": [[CROP[0].start, CROP[0].stop], [CROP[1].start, CROP[1].stop]], "start_xy_yaw": START, "goal_xy": GOAL, "free_share": float(depot_free.mean())},
        "files": rows,
    }  # fmt: skip
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    table = markdown(rows)
    print(table)
    if args.doc:
        write_table(args.doc, table)


def write_table(doc: str, table: str) -> None:
    """Put ``table`` between the page's markers."""
    page = Path(doc).read_text()
    if MARK_BEGIN in page and MARK_END in page:
        head, rest = page.split(MARK_BEGIN, 1)
        _, tail = rest.split(MARK_END, 1)
        Path(doc).write_text(f"{head}{MARK_BEGIN}\n{table}\n{MARK_END}{tail}")


def markdown(rows: list[dict]) -> str:
    lines = [
        "| sample_primitives/ | reads before / now | primitives | swept cells before -> now | "
        "allowed before, crossing a blocked cell (path / touching): dots | same: depot | "
        "depot plan: primitives, m, drivable | plan before: drivable |",
        "|---|---|---|---|---|---|---|---|",
    ]
    pct = lambda d: f"{100 * d['share_through']:.1f}% / {100 * d['share_touching']:.1f}%"  # noqa: E731
    for r in rows:
        if not r["reads_after"]:
            why = r["why_not_after"].split(": ", 2)[-1].split(". ")[0]
            lines.append(f"| {r['file']} | {'yes' if r['reads_before'] else 'no'} / no: {why} | | | | | | |")
            continue
        plan = r["plan"]
        planned = (
            f"{plan['primitives']}, {plan['length_m']:.1f}, {'yes' if plan.get('drivable') else 'no'}"
            if plan["planned"]
            else plan["why"]
        )
        before = r.get("plan_before")
        if before is None:
            was = "(did not read)"
        elif not before["planned"]:
            was = before["why"]
        else:
            was = (
                "yes"
                if before["drivable"]
                else f"no ({before['blocked_touched_cells']} blocked cells touched)"
            )
        lines.append(
            f"| {r['file']} | {'yes' if r['reads_before'] else 'no'} / yes | {r['primitives']} | "
            f"{r['swept_cells_before']} -> {r['swept_cells_after']} | {pct(r['single_cell_obstacles'])} | "
            f"{pct(r['depot'])} | {planned} | {was} |"
        )  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()
