"""Relabel driver-model datasets collected under the earlier speed rule (+/- 1 m/s of speed change
per step is FASTER / SLOWER) by the layer rule (the change of the ego's lattice speed layer over
the step, deep_irl.envs.drivers.meta_action) without driving them again
(deep_irl.envs.demos.relabel_speed_layers: exact except an episode's last decision, which keeps
its label; tests/test_drivers.py checks it against a fresh collection). ``meta.speed_labels``
becomes ``layer``.

    python scripts/migrate_speed_labels.py data/highway_{idm,aggressive,defensive}.npz
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+")
    args = ap.parse_args(argv)
    from deep_irl.data import load_dataset
    from deep_irl.envs.demos import relabel_speed_layers
    from deep_irl.envs.drivers import DRIVER_MODELS, SPEED_LABELS
    from deep_irl.envs.highway import ACTION_NAMES

    for path in args.paths:
        ds = load_dataset(path)
        meta = dict(ds.meta or {})
        if meta.get("style") not in DRIVER_MODELS:
            raise SystemExit(f"{path}: style {meta.get('style')!r} is not a driver model: nothing to relabel")
        if meta.get("speed_labels") == SPEED_LABELS:
            raise SystemExit(f"{path}: speed_labels is {SPEED_LABELS!r} already")
        before = np.bincount([int(a[0]) for a in ds.actions], minlength=len(ACTION_NAMES))
        counts = relabel_speed_layers(ds)
        after = np.bincount([int(a[0]) for a in ds.actions], minlength=len(ACTION_NAMES))
        ds.validate()
        ds.save(path)
        share = ", ".join(f"{n} {b} -> {a}" for n, b, a in zip(ACTION_NAMES, before, after, strict=True))
        print(
            f"{path}: {len(ds)} decisions, {counts['changed']} relabelled "
            f"({counts['kept_last']} last decisions kept, {counts['unavailable']} unavailable -> IDLE): {share}"
        )


if __name__ == "__main__":
    main()
