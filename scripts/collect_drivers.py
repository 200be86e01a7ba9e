"""The repository's name for ``deep-irl-collect`` (the installed command; docs/highway.md), with
the flags the results pages quote: each flag is the command's setting of the same name.

    OMP_NUM_THREADS=1 python scripts/collect_drivers.py --workers 2     # = deep-irl-collect workers=2
    OMP_NUM_THREADS=1 python scripts/collect_drivers.py --styles vi --episodes 10
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--styles", nargs="*", default=["idm", "aggressive", "defensive", "vi"])
    ap.add_argument("--densities", nargs="*", type=float, default=[0.6, 1.0, 1.5])
    ap.add_argument("--episodes", type=int, default=67)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "data"))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--target-speeds", nargs="+", type=float, default=[10.0, 15.0, 20.0, 25.0, 30.0])
    ap.add_argument("--collisions", default="absorbing")
    ap.add_argument("--lane-changes", default="root")
    a = ap.parse_args(argv)
    from deep_irl.app import collect

    listed = lambda v: "[" + ",".join(str(x) for x in v) + "]"  # noqa: E731
    sys.argv = [
        "deep-irl-collect",
        f"style={listed(a.styles)}",
        f"densities={listed(a.densities)}",
        f"episodes={a.episodes}",
        f"seed={a.seed}",
        f"out={a.out}",
        f"workers={a.workers}",
        f"target_speeds={listed(a.target_speeds)}",
        f"collisions={a.collisions}",
        f"lane_changes={a.lane_changes}",
    ]
    collect.main()


if __name__ == "__main__":
    main()
