"""What every deep-irl command shares: the path rule, the device, the data splits, one
``problem_from_cfg``, and loading a trained model back from its checkpoint.

The path rule (docs/training.md): a path a user types is relative to the current directory
(Hydra's ``to_absolute_path``); ``pkg://REL`` names a file shipped inside the installed package
(``pkg://datasets/navigation.npz`` is ``<site-packages>/deep_irl/datasets/navigation.npz``).
"""

from __future__ import annotations

import logging
import os
from importlib import resources
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from deep_irl.data import DatasetError, GridDataset, LatticeDataset, Problem, load_dataset
from deep_irl.data.augment import augment
from deep_irl.rewards import RewardNet
from deep_irl.training.checkpoint import CheckpointError, load_checkpoint, read_metadata

log = logging.getLogger("deep_irl")

PACKAGE_DIR = Path(str(resources.files("deep_irl")))
CONF_DIR = str(PACKAGE_DIR / "conf")
PKG_PREFIX = "pkg://"


# ---------------------------------------------------------------------- paths
def resolve_path(p: str | os.PathLike) -> Path:
    """A user's path -> an absolute path: ``pkg://REL`` inside the package, ``~`` expanded, and
    anything relative taken from the current directory (where the command was started)."""
    s = os.fspath(p)
    if s.startswith(PKG_PREFIX):
        rel = s[len(PKG_PREFIX) :].lstrip("/")
        target = PACKAGE_DIR / rel
        if not target.exists():
            shipped = sorted(
                f"{PKG_PREFIX}datasets/{f.name}" for f in (PACKAGE_DIR / "datasets").glob("*.npz")
            )
            raise FileNotFoundError(f"{s}: no such file shipped with deep-irl; shipped datasets: {shipped}")
        return target
    q = Path(os.path.expanduser(s))
    if q.is_absolute():
        return q
    from hydra.utils import to_absolute_path  # the directory the command started in, inside Hydra or not

    return Path(to_absolute_path(str(q)))


def canonical_path(p: str | os.PathLike) -> str:
    """How a run records a path: ``pkg://`` names as they are, anything else absolute (so the
    record stays valid when a later command runs from another folder)."""
    s = os.fspath(p)
    return s if s.startswith(PKG_PREFIX) else str(resolve_path(s))


def display_path(p: str | os.PathLike) -> str:
    """A path as a user would type it: relative to the current directory when below it."""
    p = Path(p)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


# ---------------------------------------------------------------------- device, splits, problems
def resolve_device(name: str) -> torch.device:
    """``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA when available)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device={name} but no CUDA device is available; use cpu or auto")
    return dev


def load_data(cfg: DictConfig) -> GridDataset | LatticeDataset:
    """The run's dataset file (``data.path``), with ``data.incomplete`` applied (size limit
    ``data.max_array_gb``)."""
    gb = cfg.data.get("max_array_gb")
    ds = load_dataset(resolve_path(cfg.data.path), None if gb is None else int(float(gb) * 2**30))
    speeds = cfg.data.get("target_speeds")
    if speeds is not None:
        check_target_speeds(ds, [float(v) for v in speeds])
    check_lattice_rules(ds, cfg.data)
    densities = cfg.data.get("densities")
    if densities is not None:
        ds = select_densities(ds, [float(d) for d in densities])
    return apply_incomplete(ds, str(cfg.data.get("incomplete") or "truncate"))


def check_target_speeds(ds, speeds: list[float]) -> None:
    """Refuse a driving dataset whose ego target speeds (the lattice's speed layers:
    ``meta.target_speeds``, else its ``meta.env_config``'s, else highway-env's 20/25/30) differ
    from ``data.target_speeds``: its features would mean other speeds than the ones driven."""
    from deep_irl.envs.demos import target_speeds_of

    meta = getattr(ds, "meta", None) or {}
    have = meta.get("target_speeds")
    have = list(target_speeds_of(meta.get("env_config") or {})) if have is None else [float(v) for v in have]
    if len(have) != len(speeds) or not np.allclose(have, speeds):
        fmt = lambda v: "[" + ", ".join(f"{x:g}" for x in v) + "]"  # noqa: E731
        raise DatasetError(
            f"{ds.source}: collected with the ego target speeds {fmt(have)} m/s (meta.target_speeds), "
            f"but data.target_speeds={fmt(speeds)}. Recollect it with `python scripts/collect_drivers.py "
            f"--target-speeds {' '.join(f'{x:g}' for x in speeds)}` (docs/highway.md), or train on it as it "
            f"is with data.target_speeds={fmt(have)}."
        )


LATTICE_RULES: dict[str, str] = {"collisions": "terminal", "lane_changes": "any"}
"""The lattice rules a driving dataset records in ``meta`` (deep_irl.envs.highway
COLLISION_RULES / LANE_CHANGE_RULES), each with the value of files that predate it."""


def check_lattice_rules(ds, data_cfg) -> None:
    """Refuse a driving dataset whose lattices were built under another rule than ``data.<rule>``
    (``data.collisions``, ``data.lane_changes``; unset: not checked): its transitions would not
    be the ones planned on when driving."""
    meta = getattr(ds, "meta", None) or {}
    for key, before in LATTICE_RULES.items():
        want = data_cfg.get(key)
        if want is None:
            continue
        have = str(meta.get(key) or before)
        if have != str(want):
            flag = key.replace("_", "-")
            raise DatasetError(
                f"{ds.source}: its lattices were built with {key}={have} (meta.{key}), but "
                f"data.{key}={want}. Recollect it with `python scripts/collect_drivers.py --{flag} {want}` "
                f"(docs/highway.md), or train on it as it is with data.{key}={have}."
            )


def select_densities(ds, densities: list[float]):
    """The lattices of a driving dataset collected at the given ``vehicles_density`` values
    (``extras.density``; data.densities)."""
    if not isinstance(ds, LatticeDataset) or "density" not in ds.extras:
        raise DatasetError(
            f"{ds.source}: data.densities={densities} needs a lattice dataset with extras.density "
            "(scripts/collect_drivers.py writes it); set data.densities=null for this file."
        )
    dens = np.asarray(ds.extras["density"], dtype=np.float64)
    keep = np.flatnonzero(np.any(np.isclose(dens[:, None], np.asarray(densities)[None], atol=1e-4), axis=1))
    if len(keep) == 0:
        have = sorted({round(float(d), 4) for d in dens})
        raise DatasetError(
            f"{ds.source}: no decisions at data.densities={densities}; the file holds densities {have}."
        )
    return ds.subset(keep)


def apply_incomplete(ds, policy: str):
    """Demonstrations that stop before their map's goal: counted and logged, then kept as
    truncated paths (``truncate``), left out (``drop``) or refused (``error``)."""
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
            "data.incomplete=error refuses them. Use data.incomplete=truncate (their likelihood up to where "
            "they stop) or data.incomplete=drop (leave them out)."
        )
    if policy == "drop":
        if n == len(ds):
            raise DatasetError(
                f"{ds.source}: every demonstration stops before its goal; data.incomplete=drop leaves none."
            )
        log.warning(
            "%s: %d of %d demonstrations stop before their goal (%s): dropped (data.incomplete=drop)",
            ds.source,
            n,
            len(ds),
            first,
        )
        return ds.keep_trajectories(~cut)
    log.warning(
        "%s: %d of %d demonstrations stop before their goal (%s): used up to where they stop "
        "(data.incomplete=truncate)",
        ds.source,
        n,
        len(ds),
        first,
    )
    return ds


def load_splits(cfg: DictConfig) -> tuple[GridDataset | LatticeDataset, ...]:
    """The dataset's train / val / test parts (split by map or map group), optionally reduced."""
    ds = load_data(cfg)
    max_maps = cfg.data.get("max_maps")
    if max_maps:
        ds = ds.subset(range(min(int(max_maps), ds.n_maps)))
    parts = ds.split(list(cfg.data.split), seed=int(cfg.data.split_seed))
    train = parts[0]
    per_map = cfg.data.get("demos_per_map")
    if per_map:
        train = limit_demos(train, int(per_map), seed=int(cfg.data.split_seed))
    group = cfg.data.get("augment") or "none"
    if group != "none":
        if not isinstance(train, GridDataset):
            raise ValueError(
                f"data.augment={group}: symmetry augmentation applies to grid maps, not lattices"
            )
        train = augment(train, group)  # the training maps only: held-out maps stay as recorded
    return (train, *parts[1:])


def limit_demos(ds, per_map: int, seed: int):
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


def problem_from_cfg(ds: GridDataset | LatticeDataset, cfg: DictConfig, device: torch.device) -> Problem:
    """A dataset split as planner tensors, with the run's planner semantics."""
    p = cfg.planner
    return Problem(
        ds,
        horizon=p.horizon,
        gamma=p.gamma,
        device=device,
        horizon_factor=float(p.get("horizon_factor", 1.0)),
        reach_goal=bool(p.get("reach_goal", False)),
        align=str(p.get("align", "end")),
    )


def world_gamma(cfg: DictConfig, dataset) -> float | None:
    """The discount EVD is measured with: ``data.world_gamma``, else the dataset's own."""
    g = cfg.data.get("world_gamma")
    if g is None:
        g = dataset.meta.get("gamma")
    return None if g is None else float(g)


def planner_kwargs(cfg: DictConfig) -> dict:
    return {"method": cfg.planner.method, "compile": bool(cfg.planner.compile)}


# ---------------------------------------------------------------------- trained models
def checkpoint_path(ckpt: str | os.PathLike) -> Path:
    """A run directory or a .safetensors file -> the checkpoint file. For a run directory that is
    the run's selected model: ``best.safetensors`` when it trained with ``trainer.select=best``
    (and has one), else ``last.safetensors``."""
    p = resolve_path(ckpt)
    if p.is_dir():
        folder = p / "checkpoints"
        p = folder / "last.safetensors"
        best = folder / "best.safetensors"
        if best.exists() and p.exists():
            trainer = read_metadata(p).get("config", {}).get("trainer", {})
            if trainer.get("select") == "best":
                p = best
    if not p.exists():
        raise FileNotFoundError(f"{p}: no checkpoint (pass a run directory or a .safetensors file)")
    return p


def run_dir_of_checkpoint(path: Path) -> Path:
    """``<run>/checkpoints/x.safetensors`` -> ``<run>``; a loose file -> its folder."""
    return path.parent.parent if path.parent.name == "checkpoints" else path.parent


def run_config(path: Path) -> DictConfig:
    """The resolved config a checkpoint was trained with."""
    return OmegaConf.create(read_metadata(path)["config"])


def instantiate_model(model_cfg: DictConfig, in_channels: int, extra: dict | None = None) -> RewardNet:
    """The configured reward network. ``extra`` (a dataset's ``model_kwargs``, e.g. a lattice's
    primitives) is passed as objects, past OmegaConf (which would turn dataclasses into configs)."""
    if not extra:
        return hydra.utils.instantiate(model_cfg, in_channels=in_channels)
    return hydra.utils.instantiate(model_cfg, in_channels=in_channels, _partial_=True)(**extra)


def load_trained(
    ckpt: str | os.PathLike,
    in_channels: int,
    device: str | torch.device = "cpu",
    feature_names: list[str] | None = None,
    **model_kwargs,
) -> tuple[RewardNet, DictConfig]:
    """Rebuild the reward network of a checkpoint and load its weights: (model in eval mode, run config).

    ``feature_names``: the channels of the data it will see; refused (CheckpointError) when they
    differ from the ones it was trained on (checkpoints record them). ``model_kwargs``: what the
    network needs besides the channels (a dataset's ``model_kwargs``)."""
    path = checkpoint_path(ckpt)
    meta = read_metadata(path)
    cfg = OmegaConf.create(meta["config"])
    trained = (meta.get("extra") or {}).get("trained_on", {}).get("feature_names")
    if feature_names is not None and trained is not None and list(feature_names) != list(trained):
        raise CheckpointError(
            f"{path}: trained on the feature channels {trained}, but the data has {list(feature_names)} "
            "(same names in the same order are needed). Evaluate on data made like the training data."
        )
    if trained is not None and len(trained) != in_channels:
        raise CheckpointError(
            f"{path}: trained on {len(trained)} feature channels {trained}, the data has {in_channels}."
        )
    model = instantiate_model(cfg.model, in_channels, model_kwargs)
    load_checkpoint(path, model, restore_torch_rng=False)
    return model.to(device).eval(), cfg
