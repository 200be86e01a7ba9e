"""The dataset rules a run applies between the file and the problem, with plain arguments.

:func:`read_dataset`: load a file and check it was made the way the run expects (a driving
dataset's ego target speeds and lattice rules), keep the decisions of some traffic densities, and
handle demonstrations cut short before their goal (``incomplete``: truncate | drop | error).
:func:`split_dataset`: split it by map (or map group), keep the first maps, cap the
demonstrations per training map and augment the training maps by the grid's symmetries.

Messages name these functions' arguments; the app layer says which config keys set them
(``DatasetError.settings``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence

import numpy as np

from deep_irl.data.archive import DatasetError
from deep_irl.data.augment import augment as augment_maps
from deep_irl.data.base import Dataset, load_dataset
from deep_irl.data.grid import GridDataset
from deep_irl.data.ttc_lattice import TTCLatticeDataset
from deep_irl.data.windows import demonstration_windows

log = logging.getLogger("deep_irl")

INCOMPLETE_RULES = ("truncate", "drop", "error")
#: The lattice rules a driving dataset records in ``meta`` (deep_irl.envs.highway COLLISION_RULES /
#: LANE_CHANGE_RULES), each with the value of files that predate it.
LATTICE_RULES: dict[str, str] = {"collisions": "terminal", "lane_changes": "any"}
RECOLLECT = "deep-irl-collect"  # the command that rebuilds driving datasets (docs/highway.md)
#: How a driver-model dataset labels speed decisions (deep_irl.envs.drivers.meta_action), with the
#: value of files that predate ``meta.speed_labels``; ``planner``: the vi expert's own choices.
SPEED_LABELS_BEFORE = "threshold"


def read_dataset(
    path: str | os.PathLike,
    *,
    max_array_gb: float | None = 4,
    target_speeds: Sequence[float] | None = None,
    collisions: str | None = None,
    lane_changes: str | None = None,
    speed_labels: str | None = None,
    densities: Sequence[float] | None = None,
    incomplete: str = "truncate",
    primitives: str | os.PathLike | None = None,
) -> Dataset:
    """The dataset at ``path`` with the rules above applied. ``target_speeds``, ``collisions``,
    ``lane_changes``: what a driving dataset must have been collected with (None: not checked);
    ``speed_labels``: how a driver model's speed decisions must be labelled (None: not checked);
    ``densities``: keep only the decisions collected at these ``vehicles_density`` values;
    ``primitives``: a pose-lattice dataset's paths driven with this primitive file instead of its
    own (:func:`use_primitives`)."""
    limit = None if max_array_gb is None else int(float(max_array_gb) * 2**30)
    ds = load_dataset(path, limit)
    if primitives is not None:
        ds = use_primitives(ds, primitives)
    if target_speeds is not None:
        check_target_speeds(ds, [float(v) for v in target_speeds])
    check_lattice_rules(ds, {"collisions": collisions, "lane_changes": lane_changes})
    if speed_labels is not None:
        check_speed_labels(ds, str(speed_labels))
    if densities is not None:
        ds = select_densities(ds, [float(d) for d in densities])
    return apply_incomplete(ds, incomplete)


def split_dataset(
    ds: Dataset,
    split: Sequence[float],
    split_seed: int = 0,
    *,
    max_maps: int | None = None,
    demos_per_map: int | None = None,
    windows: int | None = None,
    augment: str = "none",
) -> tuple[Dataset, ...]:
    """The dataset's train / val [/ test] parts, split by map or map group with ``split_seed``;
    ``max_maps``: the first maps only; ``demos_per_map``: at most that many demonstrations per
    training map; ``windows``: train on a window around each demonstration, its bounding box
    grown by this many cells (:mod:`deep_irl.data.windows`; None: the whole maps); ``augment``:
    the training maps under the grid's symmetries. Held-out maps stay whole and as recorded."""
    if max_maps:
        ds = ds.subset(range(min(int(max_maps), ds.n_maps)))
    parts = ds.split(list(split), seed=int(split_seed))
    train = parts[0]
    if demos_per_map:
        train = limit_demos(train, int(demos_per_map), seed=int(split_seed))
    if windows is not None:
        train = demonstration_windows(train, int(windows))
    if augment != "none":
        if not isinstance(train, GridDataset):
            raise DatasetError(
                f"{ds.source}: augment={augment}: symmetry augmentation applies to grid maps, not to "
                f"{type(train).__name__}. Use augment=none.",
                ("augment",),
            )
        train = augment_maps(train, augment)
    return (train, *parts[1:])


def _fmt(v: Sequence[float]) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def check_target_speeds(ds: Dataset, speeds: list[float]) -> None:
    """Refuse a driving dataset whose ego target speeds (the lattice's speed layers:
    ``meta.target_speeds``, else its ``meta.env_config``'s, else highway-env's 20/25/30) differ
    from ``speeds``: its features would mean other speeds than the ones driven."""
    from deep_irl.envs.demos import target_speeds_of  # lazily: highway-env only for driving data

    meta = ds.meta or {}
    have = meta.get("target_speeds")
    have = list(target_speeds_of(meta.get("env_config") or {})) if have is None else [float(v) for v in have]
    if len(have) != len(speeds) or not np.allclose(have, speeds):
        raise DatasetError(
            f"{ds.source}: collected with the ego target speeds {_fmt(have)} m/s (meta.target_speeds), "
            f"but target_speeds={_fmt(speeds)}. Recollect it with `{RECOLLECT} target_speeds="
            f"{_fmt(speeds)}` (docs/highway.md), or train on it as it is with target_speeds={_fmt(have)}.",
            ("target_speeds",),
        )


def check_lattice_rules(ds: Dataset, wanted: dict[str, str | None]) -> None:
    """Refuse a driving dataset whose lattices were built under another rule than ``wanted``
    (``collisions``, ``lane_changes``; None: not checked): its transitions would not be the ones
    planned on when driving."""
    meta = ds.meta or {}
    for key, before in LATTICE_RULES.items():
        want = wanted.get(key)
        if want is None:
            continue
        have = str(meta.get(key) or before)
        if have != str(want):
            raise DatasetError(
                f"{ds.source}: its lattices were built with {key}={have} (meta.{key}), but {key}={want}. "
                f"Recollect it with `{RECOLLECT} {key}={want}` (docs/highway.md), or train on it as it is "
                f"with {key}={have}.",
                (key,),
            )


def check_speed_labels(ds: Dataset, want: str) -> None:
    """Refuse a driver-model dataset whose speed decisions were labelled by another rule than
    ``want`` (``meta.speed_labels``; files before it: the +/- 1 m/s ``threshold`` rule): its FASTER
    / SLOWER would not be the lattice's one-layer moves (docs/highway.md). The ``vi`` expert's
    files (its own lattice choices) are not checked."""
    meta = ds.meta or {}
    if meta.get("style") in (None, "vi") or meta.get("speed_labels") == "planner":
        return
    have = str(meta.get("speed_labels") or SPEED_LABELS_BEFORE)
    if have != want:
        raise DatasetError(
            f"{ds.source}: its speed decisions were labelled by the {have!r} rule (meta.speed_labels), "
            f"but speed_labels={want}. Recollect it with `{RECOLLECT} style={meta.get('style')}` "
            f"(docs/highway.md), or train on it as it is with speed_labels={have}.",
            ("speed_labels",),
        )


def use_primitives(ds: Dataset, path: str | os.PathLike) -> Dataset:
    """A pose-lattice dataset with the primitive file at ``path`` instead of its own
    (:meth:`~deep_irl.data.PoseLatticeDataset.with_primitives`)."""
    from deep_irl.data.pose_lattice import PoseLatticeDataset
    from deep_irl.mdp.primitives import PrimitiveError, read_primitives

    if not isinstance(ds, PoseLatticeDataset):
        raise DatasetError(
            f"{ds.source}: primitives={os.fspath(path)} applies to pose-lattice datasets (a car's paths), not to "
            f"{type(ds).__name__}. Use primitives=null.",
            ("primitives",),
        )
    try:
        prims = read_primitives(path)
    except PrimitiveError as e:
        raise DatasetError(str(e), ("primitives",)) from None
    return ds.with_primitives(prims)


def select_densities(ds: Dataset, densities: list[float]) -> Dataset:
    """The lattices of a driving dataset collected at the given ``vehicles_density`` values
    (``extras.density``)."""
    if not isinstance(ds, TTCLatticeDataset) or "density" not in ds.extras:
        raise DatasetError(
            f"{ds.source}: densities={densities} needs a TTC lattice dataset with extras.density "
            f"(as `{RECOLLECT}` writes them); use densities=null for this file.",
            ("densities",),
        )
    dens = np.asarray(ds.extras["density"], dtype=np.float64)
    keep = np.flatnonzero(np.any(np.isclose(dens[:, None], np.asarray(densities)[None], atol=1e-4), axis=1))
    if len(keep) == 0:
        have = sorted({round(float(d), 4) for d in dens})
        raise DatasetError(
            f"{ds.source}: no decisions at densities={densities}; the file holds densities {have}.",
            ("densities",),
        )
    return ds.subset(keep)


def apply_incomplete(ds: Dataset, policy: str) -> Dataset:
    """Demonstrations that stop before their map's goal: counted and logged, then kept as
    truncated paths (``truncate``), left out (``drop``) or refused (``error``)."""
    if policy not in INCOMPLETE_RULES:
        raise DatasetError(
            f"incomplete={policy!r} is not a rule; use one of {', '.join(INCOMPLETE_RULES)}.", ("incomplete",)
        )
    if not isinstance(ds, GridDataset):
        return ds
    cut = ds.incomplete()
    n = int(cut.sum())
    if n == 0:
        return ds
    j = int(np.flatnonzero(cut)[0])
    first = f"first: trajectory {j} on map {int(ds.traj_map[j])} ends at {tuple(int(x) for x in ds.trajectories[j][-1])}"
    if policy == "error":
        raise DatasetError(
            f"{ds.source}: {n} of {len(ds)} demonstrations stop before their map's goal ({first}); "
            "incomplete=error refuses them. Use incomplete=truncate (their likelihood up to where "
            "they stop) or incomplete=drop (leave them out).",
            ("incomplete",),
        )
    if policy == "drop":
        if n == len(ds):
            raise DatasetError(
                f"{ds.source}: every demonstration stops before its goal; incomplete=drop leaves none.",
                ("incomplete",),
            )
        log.warning(
            "%s: %d of %d demonstrations stop before their goal (%s): dropped (incomplete=drop)",
            ds.source,
            n,
            len(ds),
            first,
        )
        return ds.keep_trajectories(~cut)
    log.warning(
        "%s: %d of %d demonstrations stop before their goal (%s): used up to where they stop "
        "(incomplete=truncate)",
        ds.source,
        n,
        len(ds),
        first,
    )
    return ds


def limit_demos(ds: Dataset, per_map: int, seed: int) -> Dataset:
    """Keep the first ``per_map`` demonstrations of each map (in a seeded random order)."""
    order = np.random.default_rng(seed).permutation(len(ds))
    count: dict[int, int] = {}
    keep = []
    for j in order:
        m = int(ds.traj_map[j])
        if count.get(m, 0) < per_map:
            count[m] = count.get(m, 0) + 1
            keep.append(int(j))
    keep.sort()
    ds.trajectories = [ds.trajectories[j] for j in keep]
    ds.traj_map = ds.traj_map[keep]
    if ds.actions is not None:
        ds.actions = [ds.actions[j] for j in keep]
    return ds
