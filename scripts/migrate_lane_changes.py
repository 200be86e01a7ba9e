"""Rewrite driver-model datasets collected under ``lane_changes="any"`` as ``lane_changes="root"``
without driving them again: LANE_LEFT / LANE_RIGHT become unavailable at every node after the
root step, ``meta.lane_changes`` becomes ``root``. Exact for the driver models (idm, aggressive,
defensive): they never plan on the lattice, so collecting with ``--lane-changes root`` makes the
same decisions and lattices but for that availability (tests/test_drivers.py checks it). Not for
``vi``, whose decisions come from the lattice: recollect it.

    python scripts/migrate_lane_changes.py data/highway_idm.npz ...
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+")
    args = ap.parse_args(argv)
    from deep_irl.data import load_dataset
    from deep_irl.envs.drivers import DRIVER_MODELS
    from deep_irl.envs.highway import LANE_LEFT, LANE_RIGHT

    for path in args.paths:
        ds = load_dataset(path)
        meta = dict(ds.meta or {})
        if meta.get("style") not in DRIVER_MODELS:
            raise SystemExit(
                f"{path}: style {meta.get('style')!r} plans on the lattice; recollect it instead"
            )
        if meta.get("lane_changes", "any") != "any":
            raise SystemExit(f"{path}: lane_changes is {meta.get('lane_changes')!r} already")
        T = ds.extras["grid_shape"][:, 2]  # (N,) time steps of each lattice
        later = (np.arange(ds.available.shape[1])[None, :] % T[:, None]) > 0
        ds.available[..., LANE_LEFT] &= ~later
        ds.available[..., LANE_RIGHT] &= ~later
        meta["lane_changes"] = "root"
        ds.meta = meta
        ds.validate()
        ds.save(path)
        print(f"{path}: {len(ds)} lattices, lane changes after the root removed")


if __name__ == "__main__":
    main()
