"""The repository's name for ``deep-irl-worlds`` (the installed command; docs/worlds.md): rebuild
the benchmark datasets into data/ by default.

    python scripts/make_datasets.py                     # = deep-irl-worlds out=data
    python scripts/make_datasets.py --only car_lattice  # = deep-irl-worlds only=[car_lattice] out=data
"""

from __future__ import annotations

import argparse

from deep_irl.app.worlds import WORLDS, build_worlds


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="data", help="output folder (default: data, the shipped files)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", choices=WORLDS, nargs="+", default=list(WORLDS))
    p.add_argument("--maps", type=int, default=16)
    p.add_argument("--size", type=int, default=32)
    p.add_argument("--demos-per-map", type=int, default=128)
    p.add_argument("--demo-length", type=int, default=8)
    p.add_argument("--nav-terrains", type=int, default=25)
    p.add_argument("--nav-size", type=int, default=32)
    p.add_argument("--goals-per-terrain", type=int, default=4)
    p.add_argument("--paths-per-goal", type=int, nargs=2, default=(1, 4), metavar=("MIN", "MAX"))
    p.add_argument("--car-terrains", type=int, default=20)
    p.add_argument("--car-size", type=int, default=24)
    a = p.parse_args(argv)
    build_worlds(
        a.only,
        a.out,
        a.seed,
        {"maps": a.maps, "size": a.size, "demos_per_map": a.demos_per_map, "demo_length": a.demo_length},
        {
            "terrains": a.nav_terrains,
            "size": a.nav_size,
            "goals_per_terrain": a.goals_per_terrain,
            "paths_per_goal": a.paths_per_goal,
        },
        {"terrains": a.car_terrains, "size": a.car_size},
    )


if __name__ == "__main__":
    main()
