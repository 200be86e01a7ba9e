"""``deep-irl-data``: a validated dataset from a robot's own files (Hydra app).

    deep-irl-data map=maps/site.yaml recordings=[drives/] out=data/site.npz
    deep-irl-data map=maps/site.yaml recordings=[drives/a.bag,drives/b] topic=/odom out=data/site.npz
    deep-irl-data map=maps/site.yaml recordings=[drives/] primitives=output.json out=data/site_car.npz

The map is a map_server YAML; the recordings CSV files, ROS 1 bags or ROS 2 bag folders (or folders
and globs of them). Without ``primitives`` each recording becomes a grid path of single moves
(a :class:`~deep_irl.data.GridDataset`, for ``deep-irl-train data.path=...``); with a Nav2-format
primitive file it is snapped to the least-cost primitive sequence within ``tolerance_m`` (a
:class:`~deep_irl.data.PoseLatticeDataset`, for ``deep-irl-train experiment=car_lattice
data.path=...``). :mod:`deep_irl.io.recordings` has the rules. Prints a summary (the map, each
recording: kept, truncated at its goal or dropped, and why; maps, paths, steps) and writes the file
atomically; bags of more than 5000 messages report their progress.
"""

from __future__ import annotations

import logging
import os
import time

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from deep_irl.app.commands import run_command
from deep_irl.app.common import CONF_DIR, display_path, resolve_path
from deep_irl.app.config import ConfigError, boolean, check_config, integer, number, one_of
from deep_irl.app.overrides import start_command
from deep_irl.data import load_dataset
from deep_irl.io import recordings
from deep_irl.io.ros_map import load_ros_map
from deep_irl.mdp.primitives import read_primitives

log = logging.getLogger("deep_irl.data")
LONG_BAG = 5000  # messages: a bag this long reports its progress


def _transform(v) -> str | None:
    ok = (
        isinstance(v, list)
        and len(v) == 3
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    )
    return None if ok else "[x, y, yaw]: three numbers (metres, radians)"


RULES = {
    "goal": one_of("last", "shared", "none", None),
    "invalid": one_of(*recordings.INVALID_RULES),
    "tolerance_m": number(0.0, lo_open=True, nullable=True),
    "connectivity": one_of(4, 8),
    "transform": _transform,
    "distance_clip": number(0.0, lo_open=True, nullable=True),
    "unknown_passable": boolean,
    "lethal_threshold": integer(1),
    "occupancy_channel": boolean,
    "max_pixels": integer(1, nullable=True),
}


def run_dataset(cfg: DictConfig) -> dict:
    """Build, write and summarise the dataset ``cfg`` describes; returns the summary."""
    check_config(cfg, RULES, "deep-irl-data")
    t0 = time.perf_counter()
    entries = (
        OmegaConf.to_container(cfg.recordings) if not isinstance(cfg.recordings, str) else [cfg.recordings]
    )
    entries = [str(resolve_path(e)) for e in entries]
    if not entries:
        raise ConfigError("deep-irl-data: recordings=[] is not allowed: give at least one recorded drive")
    ros_map = load_ros_map(resolve_path(cfg.map), cfg.get("max_pixels"))
    features = {
        "unknown_passable": bool(cfg.unknown_passable),
        "lethal_threshold": int(cfg.lethal_threshold),
        "distance_clip": cfg.distance_clip,
        "extra_layers": {k: str(resolve_path(v)) for k, v in dict(cfg.extra_layers or {}).items()},
        "occupancy_channel": bool(cfg.occupancy_channel),
    }
    reading = recordings.Reading(
        invalid=str(cfg.invalid),
        topic=cfg.get("topic"),
        transform=tuple(float(v) for v in cfg.transform),
        columns=None if cfg.get("columns") is None else tuple(str(c) for c in cfg.columns),
        **features,
    )
    common = {"progress": _progress()}
    H, W = ros_map.shape
    print(f"map {display_path(ros_map.yaml_path)}: {H} x {W} cells at {ros_map.resolution:g} m")
    goal = None if cfg.goal in (None, "none") else str(cfg.goal)
    if cfg.get("primitives"):
        prims = read_primitives(resolve_path(cfg.primitives))
        if goal != "last":
            raise ConfigError(
                f"deep-irl-data: goal={cfg.goal} is not allowed with primitives: a pose-lattice dataset's goal is "
                "each recording's last cell (goal=last)"
            )
        print(
            f"primitives {display_path(prims.source)}: {len(prims)} ({prims.motion_model}, {prims.n_headings} "
            f"headings, turning radius {prims.turning_radius:g} m)"
        )
        build = recordings.lattice_dataset(
            ros_map, entries, prims, reading, tolerance_m=cfg.get("tolerance_m"), **common
        )
        unit = "poses"
    else:
        if cfg.get("tolerance_m") is not None:
            raise ConfigError(
                "deep-irl-data: tolerance_m applies to pose-lattice datasets (with primitives=)"
            )
        build = recordings.grid_dataset(
            ros_map, entries, reading, goal=goal, connectivity=int(cfg.connectivity), **common
        )
        unit = "cells"
    for o in build.outcomes:
        err = f", snapping error {o.error_m:.3g} m" if o.error_m is not None else ""
        if o.status == "kept":
            print(f"  {display_path(o.source)}: {o.points} points -> {o.steps} {unit}{err}")
        elif o.status == "truncated":
            print(
                f"  {display_path(o.source)}: {o.points} points -> {o.steps} {unit}{err}, truncated: {o.reason}"
            )
        else:
            print(f"  {display_path(o.source)}: dropped (invalid=drop): {o.reason}")
    ds = build.dataset
    out = resolve_path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ds.save(out)
    load_dataset(out)  # validates what was written, as training will read it
    n = build.counts()
    lengths = [len(p) for p in getattr(ds, "paths", None) or ds.trajectories]
    summary = {
        "out": str(out),
        "kind": ds.kind,
        "maps": ds.n_maps,
        "paths": len(ds),
        "steps": int(sum(lengths) - len(lengths)),
        **n,
        "seconds": time.perf_counter() - t0,
    }
    print(
        f"recordings: {len(build.outcomes)} read, {n['kept'] + n['truncated']} kept ({n['truncated']} truncated at "
        f"their goal), {n['dropped']} dropped"
    )
    print(
        f"dataset ({ds.kind}): {ds.n_maps} maps ({ds.meta.get('map_entries', 'one')}), {len(ds)} paths, "
        f"{summary['steps']} steps (length {min(lengths)}-{max(lengths)}, mean {np.mean(lengths):.1f}), channels "
        f"{list(ds.feature_names)} -> {display_path(out)} ({os.path.getsize(out) / 1e6:.2f} MB)"
    )
    return summary


def _progress():
    """Progress lines for long bags: every 10% of their messages."""
    shown: dict[str, int] = {}

    def report(source: str, done: int, total: int) -> None:
        if total < LONG_BAG:
            return
        tenth = int(10 * done / max(total, 1))
        if tenth > shown.get(source, 0) or done == total:
            shown[source] = tenth
            log.info(
                "%s: %d / %d messages (%d%%)", display_path(source), done, total, 100 * done // max(total, 1)
            )

    return report


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="dataset")
def _hydra_main(cfg: DictConfig) -> None:
    run_command(run_dataset, cfg, log)


def main() -> None:
    """Entry point of ``deep-irl-data``."""
    start_command("deep-irl-data", "dataset", log)
    _hydra_main()


if __name__ == "__main__":
    main()
