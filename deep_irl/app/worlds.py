"""``deep-irl-worlds``: rebuild the benchmark datasets with their experts (Hydra app).

    deep-irl-worlds out=data                              # ObjectWorld, BinaryWorld, navigation, car lattice
    deep-irl-worlds only=[car_lattice] out=data
    deep-irl-worlds only=[navigation] navigation.terrains=50 seed=1 out=/tmp/data

Each world (:mod:`deep_irl.data.worlds`, docs/worlds.md) is generated, written atomically to
``<out>/<world>.npz``, read back (validated) and summarised in one line. The shipped files are
these defaults with seed 0 (the same seed gives the same arrays).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from deep_irl.app.commands import run_command
from deep_irl.app.common import CONF_DIR, display_path, resolve_path
from deep_irl.app.config import ConfigError, check_config, integer
from deep_irl.app.overrides import start_command

log = logging.getLogger("deep_irl.worlds")
WORLDS = ("objectworld", "binaryworld", "navigation", "car_lattice")
RULES = {
    "seed": integer(0),
    **{f"grid_worlds.{k}": integer(1) for k in ("maps", "size", "demos_per_map", "demo_length")},
    **{
        f"{w}.{k}": integer(1)
        for w in ("navigation", "car_lattice")
        for k in ("terrains", "size", "goals_per_terrain")
    },
}


def build_worlds(
    only: Sequence[str],
    out: str | os.PathLike,
    seed: int = 0,
    grid_worlds: dict | None = None,
    navigation: dict | None = None,
    car_lattice: dict | None = None,
) -> list[str]:
    """Generate, save, read back and summarise the worlds ``only`` into the folder ``out`` (the
    settings as in conf/worlds.yaml); returns the summary lines."""
    from deep_irl.data import load_dataset
    from deep_irl.data.experts import ExpertWorld
    from deep_irl.data.worlds import make_binaryworld, make_car_lattice, make_navigation, make_objectworld

    unknown = [w for w in only if w not in WORLDS]
    if unknown or not only:
        raise ConfigError(
            f"deep-irl-worlds: only={list(only)} is not allowed: expected a list of {', '.join(WORLDS)}"
        )
    g = {"maps": 16, "size": 32, "demos_per_map": 128, "demo_length": 8, **(grid_worlds or {})}
    nav = {"terrains": 25, "size": 32, "goals_per_terrain": 4, "paths_per_goal": (1, 4), **(navigation or {})}
    car = {
        "terrains": 20,
        "size": 24,
        "goals_per_terrain": 4,
        "paths_per_goal": (1, 3),
        **(car_lattice or {}),
    }
    world = ExpertWorld(
        int(g["maps"]), int(g["size"]), int(g["demos_per_map"]), int(g["demo_length"]), int(seed)
    )
    makers = {
        "objectworld": lambda: make_objectworld(world),
        "binaryworld": lambda: make_binaryworld(world),
        "navigation": lambda: make_navigation(
            int(nav["terrains"]),
            int(nav["size"]),
            int(nav["goals_per_terrain"]),
            _pair(nav["paths_per_goal"]),
            int(seed),
        ),
        "car_lattice": lambda: make_car_lattice(
            int(car["terrains"]),
            int(car["size"]),
            int(car["goals_per_terrain"]),
            _pair(car["paths_per_goal"]),
            int(seed),
        ),
    }
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    lines = []
    for name in only:
        t0 = time.perf_counter()
        ds = makers[name]()
        path = folder / f"{name}.npz"
        ds.save(path)
        load_dataset(path)
        lines.append(summary(name, ds, path, time.perf_counter() - t0))
        print(lines[-1], flush=True)
    return lines


def _pair(v) -> tuple[int, int]:
    lo, hi = (int(x) for x in v)
    if not 1 <= lo <= hi:
        raise ConfigError(
            f"deep-irl-worlds: paths_per_goal={[lo, hi]} is not allowed: expected [min, max] with 1 <= min <= max"
        )
    return lo, hi


def summary(name: str, ds, path: Path, seconds: float) -> str:
    """One line per dataset: maps, trajectories, lengths, file size and generation time."""
    lengths = np.array([len(t) for t in getattr(ds, "trajectories", None) or getattr(ds, "paths", [])])
    shapes = {tuple(p.shape) for p in ds.passable}
    return (
        f"{name:12s} {ds.n_maps:4d} maps {sorted(shapes)}, {len(ds):5d} trajectories "
        f"(length {lengths.min()}-{lengths.max()}, mean {lengths.mean():.1f}), {len(ds.feature_names)} channels, "
        f"{os.path.getsize(path) / 1e6:.2f} MB -> {display_path(path)} ({seconds:.1f} s)"
    )


def run_worlds(cfg: DictConfig) -> list[str]:
    check_config(cfg, RULES, "deep-irl-worlds")
    v = OmegaConf.to_container(cfg, resolve=True)
    return build_worlds(
        list(v["only"]),
        resolve_path(v["out"]),
        int(v["seed"]),
        v["grid_worlds"],
        v["navigation"],
        v["car_lattice"],
    )


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="worlds")
def _hydra_main(cfg: DictConfig) -> None:
    run_command(run_worlds, cfg, log)


def main() -> None:
    """Entry point of ``deep-irl-worlds``."""
    start_command("deep-irl-worlds", "worlds", log)
    _hydra_main()


if __name__ == "__main__":
    main()
