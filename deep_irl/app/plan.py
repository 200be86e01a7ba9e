"""``deep-irl-plan``: plan on what deep-irl writes, from the command line (Hydra app).

    deep-irl-plan costmap=runs/site/costmaps/site.yaml start=[21,26] goal=[3,9]
    deep-irl-plan costmap=runs/site/costmaps/site.yaml world=true start=[1.2,3.5] goal=[4.0,0.25] expert=runs/a.csv
    deep-irl-plan export=runs/car/export features=maps/site.yaml world=true start=[1.0,2.0,0.0] goal=[6.5,3.0]
    deep-irl-plan export=runs/car/export features=pkg://datasets/car_lattice.npz path=78

* ``costmap=``: a grid plan on a cost map (deep-irl-costmap's ``STEM.yaml`` / ``STEM.npy``, or any
  map_server YAML): Dijkstra, 4- or 8-connected, no corner cutting, the path's cost the sum of the
  visited cells' costs (:func:`deep_irl.export.costmap.plan_on_costmap`).
* ``export=``: a car's plan with a lattice export alone (:mod:`deep_irl.export.lattice`): the
  learned cell cost swept along the export's primitives plus their learned penalties, from a start
  pose to a goal cell, on a ROS map (features extracted as the model was trained) or a dataset's map.

Prints the path (cells, length, cost; the expert's beside it when there is one), writes a figure
and, with ``save_path``, the path. Exit status 0 with a path, 2 for bad input (the message says
which setting), 4 when the goal cannot be reached.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from deep_irl.app.commands import run_command
from deep_irl.app.common import CONF_DIR, display_path, resolve_path
from deep_irl.app.config import ConfigError
from deep_irl.app.costmap import map_inputs
from deep_irl.app.figures import plot_lattice_plan, plot_plan
from deep_irl.app.overrides import start_command
from deep_irl.data import PoseLatticeDataset, load_dataset
from deep_irl.export.costmap import costmap_path_cost, load_costmap, path_length, plan_on_costmap
from deep_irl.export.lattice import export_primitives, plan_on_lattice, pose_of
from deep_irl.export.loader import load_reward_model
from deep_irl.io.recorded_paths import densify_cells, read_path_csv
from deep_irl.io.ros_map import RosMapError, load_ros_map

log = logging.getLogger("deep_irl.plan")
EXIT_NO_PATH = 4  # the goal cannot be reached (the inputs were fine)


def run_plan(cfg: DictConfig) -> dict:
    """Plan as ``cfg`` says (module docstring); returns the result (also printed)."""
    if bool(cfg.get("costmap")) == bool(cfg.get("export")):
        raise ConfigError(
            "deep-irl-plan: give costmap=<cost map .yaml/.npy> for a grid plan or export=<lattice export folder> "
            "for a car's plan (one of the two)"
        )
    result = _plan_grid(cfg) if cfg.costmap else _plan_lattice(cfg)
    if cfg.json:
        print(json.dumps(result))
    else:
        _print(result)
    return result


def _pair(cfg: DictConfig, key: str, n: int, world: bool, what: str) -> tuple:
    v = cfg.get(key)
    if v is None or len(v) != n:
        raise ConfigError(f"deep-irl-plan: {key}={v if v is None else list(v)} is not allowed: give {what}")
    try:
        vals = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ConfigError(f"deep-irl-plan: {key}={list(v)} is not allowed: give {what} (numbers)") from None
    if world:
        return vals
    if any(x != int(x) for x in vals):
        raise ConfigError(
            f"deep-irl-plan: {key}={list(v)} is not allowed: cells are integers (world=true takes metres)"
        )
    return tuple(int(x) for x in vals)


# ---------------------------------------------------------------------- grid: a cost map
def _plan_grid(cfg: DictConfig) -> dict:
    world = bool(cfg.world)
    start = _pair(cfg, "start", 2, world, "[x, y] metres" if world else "[row, col]")
    goal = _pair(cfg, "goal", 2, world, "[x, y] metres" if world else "[row, col]")
    if int(cfg.connectivity) not in (4, 8):
        raise ConfigError(f"deep-irl-plan: connectivity={cfg.connectivity} is not allowed: expected 4 or 8")
    src = resolve_path(cfg.costmap)
    if not src.is_file():
        raise FileNotFoundError(f"{src}: no such cost map (costmap=); deep-irl-costmap writes one")
    cm = load_costmap(src)
    try:
        path = plan_on_costmap(cm, start, goal, int(cfg.connectivity), world=world)
    except ValueError as e:
        raise ConfigError(f"deep-irl-plan: {e} (start={list(cfg.start)}, goal={list(cfg.goal)})") from None
    expert = _expert_cells(str(resolve_path(cfg.expert)), cm) if cfg.get("expert") else None
    result: dict = {"costmap": display_path(src), "resolution": cm.resolution, "origin": list(cm.origin)}
    if path is None:
        result["reachable"] = False
    else:
        result.update(
            reachable=True,
            start=[int(v) for v in path[0]],
            goal=[int(v) for v in path[-1]],
            cells=len(path),
            length_m=path_length(path, cm.resolution),
            cost=costmap_path_cost(cm, path),
        )
    if expert is not None:
        result["expert_cells"] = len(expert)
        if np.all(cm.passable[expert[:, 0], expert[:, 1]]):
            result["expert_cost"] = costmap_path_cost(cm, expert)
            result["expert_length_m"] = path_length(expert, cm.resolution)
    if path is not None and cfg.get("save_path"):
        result["path_file"] = _save(cfg.save_path, path)
    if cfg.plot:
        background = load_ros_map(resolve_path(cfg.background)) if cfg.get("background") else None
        out = resolve_path(cfg.out) if cfg.get("out") else src.with_name(src.stem + "_plan.png")
        title = "no path" if path is None else f"cost {result['cost']:.4g}, length {result['length_m']:.3g} m"
        result["png"] = display_path(plot_plan(background, cm, path, expert, out, title=title))
    return result


def _expert_cells(path: str, costmap) -> np.ndarray:
    """An expert path as (L, 2) cells: a .npy of cells, or a CSV of world (x, y) metres snapped to
    the cost map (densified into single moves where the path stays on passable cells)."""
    if path.endswith(".npy"):
        cells = np.load(path, allow_pickle=False)
        if cells.ndim != 2 or cells.shape[1] != 2:
            raise RosMapError(f"{path}: an expert .npy must be (L, 2) (row, col) cells, got {cells.shape}.")
        return cells.astype(np.int64)
    rec = read_path_csv(path)
    rows, cols = costmap.world_to_cell(rec.xy[:, 0], rec.xy[:, 1])
    H, W = costmap.shape
    off = (rows < 0) | (rows >= H) | (cols < 0) | (cols >= W)
    if off.any():
        k = int(np.argmax(off))
        raise RosMapError(
            f"{path}: line {rec.lines[k]}: point ({rec.xy[k, 0]:g}, {rec.xy[k, 1]:g}) m is off the cost map "
            f"{costmap.source}. Use the cost map of the map the path was recorded on."
        )
    cells = np.stack([rows, cols], 1)
    try:
        return densify_cells(cells, costmap.passable, where=path, lines=rec.lines)
    except RosMapError as e:
        log.warning("expert path drawn as its recorded points only: %s", e)
        keep = np.r_[True, np.any(np.diff(cells, axis=0) != 0, axis=1)]
        return cells[keep]


# ---------------------------------------------------------------------- lattice: an export
def _plan_lattice(cfg: DictConfig) -> dict:
    export = resolve_path(cfg.export)
    model = load_reward_model(export)
    prims = export_primitives(model)
    if not cfg.get("features"):
        raise ConfigError(
            "deep-irl-plan: export= plans on a map: give features=<ROS map .yaml or dataset .npz> (the map's "
            "features, as deep-irl-costmap takes them)"
        )
    src = resolve_path(cfg.features)
    expert = None
    tag = Path(str(cfg.features).replace("pkg://", "")).stem
    if src.suffix == ".npz":
        ds = load_dataset(src)
        m = int(cfg.map_index)
        if cfg.get("path") is not None:
            j = int(cfg.path)
            if not 0 <= j < len(ds):
                raise ConfigError(
                    f"deep-irl-plan: path={j} is not allowed: {src.name} holds paths 0..{len(ds) - 1}"
                )
            if not isinstance(ds, PoseLatticeDataset):
                raise ConfigError(
                    f"deep-irl-plan: path={j} needs a pose-lattice dataset; {src.name} is {ds.kind}"
                )
            m = int(ds.traj_map[j])
            expert = ds.paths[j]
            tag = f"{tag}_path{j}"
        else:
            tag = f"{tag}_map{m}"
        if not 0 <= m < ds.n_maps:
            raise ConfigError(
                f"deep-irl-plan: map_index={m} is not allowed: {src.name} holds maps 0..{ds.n_maps - 1}"
            )
        features, passable = ds.features[m], ds.passable[m]
        resolution, origin, names = float(ds.cell_size[m]), tuple(ds.origin[m]), list(ds.feature_names)
    elif src.suffix in (".yaml", ".yml"):
        features, passable, resolution, origin, names = map_inputs(cfg, model)
    else:
        raise ConfigError(f"deep-irl-plan: features={cfg.features}: give a ROS map .yaml or a dataset .npz")
    if abs(resolution - prims.grid_resolution) > 1e-9:
        raise ConfigError(
            f"deep-irl-plan: the map's cells are {resolution:g} m but the export's primitives are for "
            f"{prims.grid_resolution:g} m cells; plan on a map of the resolution the model was trained on"
        )
    H, W = passable.shape
    world = bool(cfg.world)
    if expert is not None and cfg.get("start") is None and cfg.get("goal") is None:
        start, goal = tuple(int(v) for v in expert[0, :3]), tuple(int(v) for v in expert[-1, 1:3])
    else:
        s = _pair(
            cfg, "start", 3, world, "[x, y, yaw] (metres, radians)" if world else "[heading index, row, col]"
        )
        g = _pair(cfg, "goal", 2, world, "[x, y] metres" if world else "[row, col]")
        start = pose_of(prims, *s, origin, (H, W)) if world else s
        goal = tuple(int(v) for v in (pose_of(prims, *g, 0.0, origin, (H, W))[1:] if world else g))
    try:
        plan = plan_on_lattice(model, features, passable, start, goal, feature_names=names)
    except ValueError as e:
        raise ConfigError(f"deep-irl-plan: {e} (start={start}, goal={goal})") from None
    result = {
        "export": display_path(export),
        "features": str(cfg.features),
        "start": list(start),
        "goal": list(goal),
    }
    result.update(plan.summary())
    if expert is not None:
        result["expert_learned_cost"] = plan.cost_of(expert)
        result["expert_primitives"] = int(len(expert) - 1)
    if plan.steps is not None and cfg.get("save_path"):
        result["path_file"] = _save(cfg.save_path, plan.steps)
    if cfg.plot:
        out = resolve_path(cfg.out) if cfg.get("out") else (export.parent / "plans" / f"{tag}.png")
        title = (
            f"{result.get('primitives', 0)} primitives, learned cost {result['learned_cost']:.3g}"
            if plan.steps is not None
            else "no path"
        )
        png = plot_lattice_plan(plan.cell_cost, passable, prims, plan.steps, expert, out, title=title)
        result["png"] = display_path(png)
    return result


def _save(where: str, arr: np.ndarray) -> str:
    out = resolve_path(where)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, arr)
    return display_path(out)


def _print(result: dict) -> None:
    if not result["reachable"]:
        print(f"no path from {result.get('start')} to {result.get('goal')}")
    elif "cells" in result:
        print(
            f"path: {result['cells']} cells from {tuple(result['start'])} to {tuple(result['goal'])}, "
            f"length {result['length_m']:.4g} m, cost {result['cost']:.6g}"
        )
        if "expert_cost" in result:
            print(
                f"expert: {result['expert_cells']} cells, length {result['expert_length_m']:.4g} m, "
                f"cost {result['expert_cost']:.6g}"
            )
    else:
        print(
            f"path: {result['primitives']} primitives from pose {tuple(result['start'])} (heading, row, col) to cell "
            f"{tuple(result['goal'])}, length {result['length_m']:.4g} m, learned cost {result['learned_cost']:.6g}, "
            f"{result['turns']} turns, {result['reverses']} reversing, arriving in heading {result['arrival_heading']}"
        )
        if "expert_learned_cost" in result:
            print(
                f"expert: {result['expert_primitives']} primitives, learned cost {result['expert_learned_cost']:.6g}"
            )
    for key in ("path_file", "png"):
        if key in result:
            print(f"  {display_path(result[key])}")


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="plan")
def _hydra_main(cfg: DictConfig) -> None:
    result = run_command(run_plan, cfg, log)
    if not result["reachable"]:
        sys.exit(EXIT_NO_PATH)


def main() -> None:
    """Entry point of ``deep-irl-plan``."""
    start_command("deep-irl-plan", "plan", log)
    _hydra_main()


if __name__ == "__main__":
    main()
