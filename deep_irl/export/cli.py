"""``deep-irl-export`` and ``deep-irl-costmap`` (Hydra apps).

    deep-irl-export ckpt=outputs/train/navigation/<run>            # -> <run>/export/
    deep-irl-costmap export=<run>/export features=data/navigation.npz map_index=3 out=costmaps/map3
    deep-irl-costmap export=<run>/export features=site.yaml out=costmaps/site   # a ROS map_server map

The cost map is written as ``<out>.npy`` (exact) and a Nav2 map_server pair ``<out>.pgm`` +
``<out>.yaml`` (docs/ros_maps.md), with the reward-to-cost scaling in the YAML comments.
"""

from __future__ import annotations

import json

import hydra
import numpy as np
from omegaconf import DictConfig

from deep_irl.training.train import CONF_DIR, resolve_path


def run_export(cfg: DictConfig) -> dict:
    from deep_irl.eval.cli import checkpoint_path
    from deep_irl.export.onnx_model import export_model

    ckpt = checkpoint_path(cfg.ckpt)
    out = resolve_path(cfg.out) if cfg.out else ckpt.parent.parent / "export"
    card = export_model(ckpt, out, cfg.get("opset"))
    print(
        f"exported {card['model']['class']} ({card['input']['channels']} channels: {card['input']['feature_names']})"
    )
    for name in ("reward.onnx", "weights.safetensors", "config.yaml", "model_card.json"):
        print(f"  {out / name}")
    return card


def map_inputs(
    cfg: DictConfig, model
) -> tuple[np.ndarray, np.ndarray, float, tuple[float, float], list[str] | None]:
    """(features (C, H, W), passable, resolution m, origin (x, y), feature names) from cfg.features."""
    src = resolve_path(cfg.features)
    if src.suffix in (".yaml", ".yml"):
        from deep_irl.io.ros_map import load_ros_map, map_features

        ros = load_ros_map(src)
        feats, passable, names, _ = map_features(ros, distance_clip=cfg.get("distance_clip"))
        return feats, passable, ros.resolution, tuple(ros.origin_xy), names
    if src.suffix == ".npz":
        from deep_irl.data import GridDataset, load_dataset

        ds = load_dataset(src)
        if not isinstance(ds, GridDataset):
            raise ValueError(f"{src}: cost maps need a grid dataset")
        i = int(cfg.map_index)
        if not 0 <= i < ds.n_maps:
            raise ValueError(f"{src}: map_index {i} outside 0..{ds.n_maps - 1}")
        return (
            ds.features[i],
            ds.passable[i],
            float(ds.cell_size[i]),
            tuple(ds.origin[i]),
            list(ds.feature_names),
        )
    if src.suffix == ".npy":
        feats = np.load(src)
        passable = (
            np.load(resolve_path(cfg.passable)) if cfg.get("passable") else np.ones(feats.shape[-2:], bool)
        )
        origin = tuple(cfg.origin) if cfg.get("origin") else (0.0, 0.0)
        return feats, passable.astype(bool), float(cfg.get("resolution") or 1.0), origin, None
    raise ValueError(f"{src}: features must be a ROS map .yaml, a dataset .npz or a (C, H, W) .npy")


def run_costmap(cfg: DictConfig) -> dict:
    from deep_irl.export.costmap import save_costmap
    from deep_irl.export.loader import load_reward_model

    model = load_reward_model(resolve_path(cfg.export))
    feats, passable, resolution, origin, names = map_inputs(cfg, model)
    cost = model.cost(feats, passable, feature_names=names)
    scaling = dict(model.card["reward_to_cost"])
    info = save_costmap(resolve_path(cfg.out), cost, resolution, origin, scaling=scaling)
    print(json.dumps({k: v for k, v in info.items() if not isinstance(v, dict)}, indent=2, default=str))
    return info


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="export")
def export_main(cfg: DictConfig) -> None:
    run_export(cfg)


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="costmap")
def costmap_main(cfg: DictConfig) -> None:
    run_costmap(cfg)
