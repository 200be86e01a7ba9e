"""Generate the benchmark datasets: ObjectWorld, BinaryWorld and the navigation maps (docs/worlds.md).

Run: ``python scripts/make_datasets.py`` (writes data/objectworld.npz, binaryworld.npz and
navigation.npz; the same ``--seed`` gives the same files' arrays).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from deep_irl.data import load_dataset
from deep_irl.data.experts import ExpertWorld
from deep_irl.data.worlds import make_binaryworld, make_car_lattice, make_navigation, make_objectworld

WORLDS = ("objectworld", "binaryworld", "navigation", "car_lattice")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (defaults: the shipped datasets)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--out",
        default="data",
        help="output folder (default: data, the shipped files)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every world (default: 0)")
    p.add_argument("--only", choices=WORLDS, nargs="+", default=list(WORLDS), help="worlds to generate")
    g = p.add_argument_group("ObjectWorld / BinaryWorld")
    g.add_argument("--maps", type=int, default=16, help="maps per world (default: 16)")
    g.add_argument("--size", type=int, default=32, help="map side in cells (default: 32)")
    g.add_argument("--demos-per-map", type=int, default=128, help="demonstrations per map (default: 128)")
    g.add_argument("--demo-length", type=int, default=8, help="states per demonstration (default: 8)")
    g = p.add_argument_group("navigation")
    g.add_argument("--nav-terrains", type=int, default=25, help="terrain maps (default: 25)")
    g.add_argument("--nav-size", type=int, default=32, help="map side in cells (default: 32)")
    g.add_argument(
        "--goals-per-terrain", type=int, default=4, help="(terrain, goal) maps per terrain (default: 4)"
    )
    g.add_argument(
        "--paths-per-goal", type=int, nargs=2, default=(1, 4), metavar=("MIN", "MAX"), help="default: 1 4"
    )
    g = p.add_argument_group("car lattice")
    g.add_argument("--car-terrains", type=int, default=20, help="terrain maps (default: 20)")
    g.add_argument("--car-size", type=int, default=24, help="map side in cells (default: 24)")
    return p.parse_args(argv)


def summary(name: str, ds, path: str, seconds: float) -> str:
    """One line per dataset: maps, trajectories, lengths, file size and generation time."""
    lengths = np.array([len(t) for t in getattr(ds, "trajectories", getattr(ds, "paths", []))])
    shapes = {tuple(p.shape) for p in ds.passable}
    return (
        f"{name:12s} {ds.n_maps:4d} maps {sorted(shapes)}, {len(ds):5d} trajectories "
        f"(length {lengths.min()}-{lengths.max()}, mean {lengths.mean():.1f}), {len(ds.feature_names)} channels, "
        f"{os.path.getsize(path) / 1e6:.2f} MB -> {path} ({seconds:.1f} s)"
    )


def main(argv: list[str] | None = None) -> None:
    """Generate, save, reload (validates the files) and summarise the selected worlds."""
    args = parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    world = ExpertWorld(args.maps, args.size, args.demos_per_map, args.demo_length, args.seed)
    makers = {
        "objectworld": lambda: make_objectworld(world),
        "binaryworld": lambda: make_binaryworld(world),
        "navigation": lambda: make_navigation(
            args.nav_terrains, args.nav_size, args.goals_per_terrain, tuple(args.paths_per_goal), args.seed
        ),
        "car_lattice": lambda: make_car_lattice(args.car_terrains, args.car_size, 4, (1, 3), args.seed),
    }
    for name in args.only:
        t0 = time.perf_counter()
        ds = makers[name]()
        path = os.path.join(args.out, f"{name}.npz")
        ds.save(path)
        load_dataset(path)
        print(summary(name, ds, path, time.perf_counter() - t0))


if __name__ == "__main__":
    main()
