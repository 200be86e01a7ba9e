"""``deep-irl-costmap``: map features -> a cost map with an exported model (Hydra app).

    deep-irl-costmap export=<run>/export features=pkg://datasets/navigation.npz map_index=3
    deep-irl-costmap export=<run>/export features=site.yaml out=costmaps/site   # a ROS map_server map

Writes ``<out>.npy`` (exact) and a Nav2 map_server pair ``<out>.pgm`` + ``<out>.yaml``
(docs/nav2.md), with the reward-to-cost scaling in the YAML comments, and prints the paths.
``out`` defaults to ``costmaps/<features>[_map<i>]`` next to the export folder (inside the run).
Features of a ROS map are extracted with the settings the model was trained with (the model
card's ``feature_extraction``), unless given here.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig

from deep_irl.app.commands import run_command
from deep_irl.app.common import CONF_DIR, display_path, resolve_path
from deep_irl.app.config import ConfigError
from deep_irl.app.overrides import start_command
from deep_irl.data import GridDataset, load_dataset
from deep_irl.export.costmap import save_costmap
from deep_irl.export.loader import RewardModel, load_reward_model
from deep_irl.io.map_features import map_features
from deep_irl.io.ros_map import load_ros_map

log = logging.getLogger("deep_irl.costmap")
EXTRACTION_ARGS = ("unknown_passable", "lethal_threshold", "distance_clip", "occupancy_channel")


def extraction_settings(cfg: DictConfig, model: RewardModel) -> dict:
    """ROS-map feature settings: the card's, with any value given on the command line on top."""
    card = dict(model.card["input"].get("feature_extraction") or {})
    out = {k: card[k] for k in EXTRACTION_ARGS if k in card}
    for k in EXTRACTION_ARGS:
        if cfg.get(k) is not None:
            out[k] = cfg.get(k)
    layers = dict(cfg.get("extra_layers") or {})
    wanted = list((card.get("extra_layers") or {}).keys())
    missing = [n for n in wanted if n not in layers]
    if missing:
        raise ConfigError(
            f"deep-irl-costmap: the model was trained with extra feature layers {wanted}; give this map's files "
            f"with extra_layers (e.g. +extra_layers.{missing[0]}=layer.png)"
        )
    out["extra_layers"] = {k: str(resolve_path(v)) for k, v in layers.items()}
    return out


def map_inputs(
    cfg: DictConfig, model: RewardModel
) -> tuple[np.ndarray, np.ndarray, float, tuple[float, float], list[str] | None]:
    """(features (C, H, W), passable, resolution m, origin (x, y), feature names) from cfg.features."""
    src = resolve_path(cfg.features)
    if src.suffix in (".yaml", ".yml"):
        ros = load_ros_map(src, cfg.get("max_pixels"))
        feats, passable, names, _ = map_features(ros, **extraction_settings(cfg, model))
        return feats, passable, ros.resolution, tuple(ros.origin_xy), names
    if src.suffix == ".npz":
        ds = load_dataset(src)
        if not isinstance(ds, GridDataset):
            raise ConfigError(f"{src}: cost maps need a grid dataset")
        i = int(cfg.map_index)
        if not 0 <= i < ds.n_maps:
            raise ConfigError(f"{src}: map_index {i} outside 0..{ds.n_maps - 1}")
        return (
            ds.features[i],
            ds.passable[i],
            float(ds.cell_size[i]),
            tuple(ds.origin[i]),
            list(ds.feature_names),
        )
    if src.suffix == ".npy":
        feats = _load_npy(src, "features")
        names = list(cfg.feature_names) if cfg.get("feature_names") else None
        _check_finite(src, feats, names)
        passable = (
            _load_npy(resolve_path(cfg.passable), "passable")
            if cfg.get("passable")
            else np.ones(feats.shape[-2:], bool)
        )
        origin = tuple(cfg.origin) if cfg.get("origin") else (0.0, 0.0)
        return feats, passable.astype(bool), float(cfg.get("resolution") or 1.0), origin, names
    raise ConfigError(f"{src}: features must be a ROS map .yaml, a dataset .npz or a (C, H, W) .npy")


def _load_npy(path: Path, what: str) -> np.ndarray:
    if not path.is_file():
        raise ConfigError(f"{path}: the {what} .npy does not exist; check the path")
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise ConfigError(f"{path}: not a readable {what} .npy ({e}); save it with numpy.save") from e


def _check_finite(path: Path, feats: np.ndarray, names: list[str] | None) -> None:
    """A NaN/inf in a (C, H, W) features .npy, named by file, channel and first bad cell (the
    model's own check could name only itself)."""
    if feats.ndim != 3 or not np.issubdtype(feats.dtype, np.number):
        return  # the model's check says what shape and type it wants
    bad = ~np.isfinite(feats)
    if bad.any():
        c, y, x = (int(i) for i in np.argwhere(bad)[0])
        name = f" ({names[c]!r})" if names and c < len(names) else ""
        channels = [int(i) for i in np.nonzero(bad.any(axis=(1, 2)))[0]]
        raise ConfigError(
            f"{path}: features must be finite: channel {c}{name} holds {feats[c, y, x]} at cell "
            f"(row {y}, col {x}) ({int(bad.sum())} non-finite values in all, in channels {channels}); "
            "replace them with values the channel means there (e.g. numpy.nan_to_num) and save again"
        )


def default_out(cfg: DictConfig, export: Path) -> Path:
    """``costmaps/<features stem>[_map<i>]`` beside the export folder (in the run directory)."""
    folder = export if export.is_dir() else export.parent
    stem = Path(str(cfg.features).replace("pkg://", "")).stem
    if stem and str(cfg.features).endswith(".npz"):
        stem = f"{stem}_map{int(cfg.map_index)}"
    return folder.parent / "costmaps" / stem


def run_costmap(cfg: DictConfig) -> dict:
    """Write the cost map of ``cfg.features`` under ``cfg.export``'s model; returns the file info."""
    export = resolve_path(cfg.export)
    model = load_reward_model(export)
    feats, passable, resolution, origin, names = map_inputs(cfg, model)
    cost = model.cost(feats, passable, feature_names=names, strict=bool(cfg.get("strict", True)))
    scaling = dict(model.card["reward_to_cost"])
    out = resolve_path(cfg.out) if cfg.out else default_out(cfg, export)
    info = save_costmap(out, cost, resolution, origin, scaling=scaling)
    finite = cost[np.isfinite(cost)]
    print(
        f"cost map {cost.shape[0]} x {cost.shape[1]} cells at {resolution:g} m, "
        f"cost {finite.min():.4g}..{finite.max():.4g} on {finite.size} passable cells"
    )
    for kind in ("yaml", "pgm", "npy"):
        if info["files"].get(kind):
            print(f"  {display_path(info['files'][kind])}")
    return info


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="costmap")
def _hydra_main(cfg: DictConfig) -> None:
    run_command(run_costmap, cfg, log)


def main() -> None:
    """Entry point of ``deep-irl-costmap``."""
    start_command("deep-irl-costmap", "costmap", log)
    _hydra_main()


if __name__ == "__main__":
    main()
