"""What every deep-irl command shares: the path rule, the device, the run's dataset and planner
from its config, and loading a trained model back from its checkpoint.

The path rule (docs/training.md): a path a user types is relative to the current directory
(Hydra's ``to_absolute_path``); ``pkg://REL`` names a file shipped with deep-irl
(``pkg://datasets/navigation.npz`` is ``<site-packages>/deep_irl/datasets/navigation.npz`` in an
installed wheel, ``data/navigation.npz`` of the repository in a checkout or editable install).

Where the shipped files are: the repository keeps its configs in ``conf/`` and its datasets in
``data/`` (the source of truth); the wheel carries them inside the package as ``deep_irl/conf``
and ``deep_irl/datasets`` (pyproject.toml maps them). :data:`CONF_DIR` and :data:`DATA_DIR` are
whichever exists.
"""

from __future__ import annotations

import logging
import os
from importlib import resources
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from deep_irl.app.config import ConfigError
from deep_irl.data import Dataset, Problem
from deep_irl.data.rules import read_dataset, split_dataset
from deep_irl.errors import SettingError
from deep_irl.planning import PlannerSpec
from deep_irl.rewards import RewardNet
from deep_irl.training.checkpoint import CheckpointError, load_checkpoint, read_metadata

log = logging.getLogger("deep_irl")

PACKAGE_DIR = Path(str(resources.files("deep_irl")))


def _shipped(in_wheel: str, in_repo: str) -> Path:
    """A folder shipped with deep-irl: inside the installed package, else the checkout's own."""
    inside = PACKAGE_DIR / in_wheel
    return inside if inside.is_dir() else PACKAGE_DIR.parent / in_repo


CONF_DIR = str(_shipped("conf", "conf"))
DATA_DIR = _shipped("datasets", "data")
#: ``pkg://`` folder names -> where they are (the names the wheel uses)
SHIPPED = {"conf": Path(CONF_DIR), "datasets": DATA_DIR}
PKG_PREFIX = "pkg://"


# ---------------------------------------------------------------------- paths
def resolve_path(p: str | os.PathLike) -> Path:
    """A user's path -> an absolute path: ``pkg://REL`` inside the package, ``~`` expanded, and
    anything relative taken from the current directory (where the command was started)."""
    s = os.fspath(p)
    if s.startswith(PKG_PREFIX):
        rel = s[len(PKG_PREFIX) :].lstrip("/")
        head, _, tail = rel.partition("/")
        target = SHIPPED[head] / tail if head in SHIPPED else PACKAGE_DIR / rel
        if not target.exists():
            shipped = sorted(f"{PKG_PREFIX}datasets/{f.name}" for f in DATA_DIR.glob("*.npz"))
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
def resolve_device(name: str, key: str = "device") -> torch.device:
    """``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA when available); ``key``: the config key
    that set it, for the message."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"{key}={name} but no CUDA device is available; use {key}=cpu or {key}=auto")
    return dev


def load_data(cfg: DictConfig) -> Dataset:
    """The run's dataset file (``data.path``) with the run's dataset rules applied
    (:func:`deep_irl.data.rules.read_dataset`: ``data.max_array_gb``, ``data.target_speeds``,
    ``data.collisions``, ``data.lane_changes``, ``data.speed_labels``, ``data.densities``, ``data.incomplete``,
    ``data.primitives``)."""
    d = cfg.data
    speeds, densities = d.get("target_speeds"), d.get("densities")
    return read_dataset(
        resolve_path(d.path),
        max_array_gb=d.get("max_array_gb"),
        target_speeds=None if speeds is None else list(speeds),
        collisions=d.get("collisions"),
        lane_changes=d.get("lane_changes"),
        speed_labels=d.get("speed_labels"),
        densities=None if densities is None else list(densities),
        incomplete=str(d.get("incomplete") or "truncate"),
        primitives=resolve_path(d.primitives) if d.get("primitives") else None,
    )


def load_splits(cfg: DictConfig) -> tuple[Dataset, ...]:
    """The dataset's train / val / test parts (:func:`deep_irl.data.rules.split_dataset`)."""
    d = cfg.data
    return split_dataset(
        load_data(cfg),
        list(d.split),
        int(d.split_seed),
        max_maps=d.get("max_maps"),
        demos_per_map=d.get("demos_per_map"),
        windows=d.get("windows"),
        augment=str(d.get("augment") or "none"),
    )


def planner_spec(node: DictConfig, command: str = "deep-irl-train") -> PlannerSpec:
    """The run's :class:`~deep_irl.planning.PlannerSpec` from its ``planner`` group (the class its
    ``_target_`` names; configs recorded before the group had one build a PlannerSpec). A refused
    value raises :class:`ConfigError` naming the ``planner.*`` key."""
    values = OmegaConf.to_container(node, resolve=True)
    target = values.pop("_target_", None) or "deep_irl.planning.PlannerSpec"
    try:
        return hydra.utils.get_class(target)(**values)
    except SettingError as e:
        raise ConfigError(f"{command}: {e.describe('planner.' + e.setting)}") from None


def problem_from_cfg(ds: Dataset, planner: PlannerSpec, device: torch.device) -> Problem:
    """A dataset split as planner tensors, with the run's planner."""
    return Problem(ds, planner, device)


def world_gamma(cfg: DictConfig, dataset) -> float | None:
    """The discount EVD is measured with: ``data.world_gamma``, else the dataset's own."""
    g = cfg.data.get("world_gamma")
    if g is None:
        g = dataset.meta.get("gamma")
    return None if g is None else float(g)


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
