"""``deep-irl-eval``: evaluate a trained checkpoint on a dataset split (Hydra app).

    deep-irl-eval ckpt=outputs/train/navigation/<run>            # the run's own test split
    deep-irl-eval ckpt=<run>/checkpoints/last.safetensors split=val
    deep-irl-eval ckpt=<run> data_path=data/other.npz split=all   # another dataset, all maps

Prints the metrics and writes them to ``<run dir>/eval_<split>.json`` (or ``out``).
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from deep_irl.data import LatticeDataset, load_dataset
from deep_irl.eval.evaluate import evaluate
from deep_irl.training.checkpoint import load_checkpoint, read_metadata
from deep_irl.training.problem import Problem
from deep_irl.training.train import (
    CONF_DIR,
    load_splits,
    planner_kwargs,
    resolve_device,
    resolve_path,
    world_gamma,
)


def checkpoint_path(ckpt: str | Path) -> Path:
    """A run directory or a .safetensors file -> the checkpoint file."""
    p = resolve_path(ckpt)
    if p.is_dir():
        p = p / "checkpoints" / "last.safetensors"
    if not p.exists():
        raise FileNotFoundError(f"{p}: no checkpoint (pass a run directory or a .safetensors file)")
    return p


def load_trained(ckpt: str | Path, in_channels: int, device: str | torch.device = "cpu"):
    """Rebuild the reward network of a checkpoint and load its weights: (model, run config)."""
    path = checkpoint_path(ckpt)
    cfg = OmegaConf.create(read_metadata(path)["config"])
    model = hydra.utils.instantiate(cfg.model, in_channels=in_channels)
    load_checkpoint(path, model, restore_torch_rng=False)
    return model.to(device).eval(), cfg


def run_eval(cfg: DictConfig) -> dict:
    path = checkpoint_path(cfg.ckpt)
    run_cfg = OmegaConf.create(read_metadata(path)["config"])
    device = resolve_device(cfg.device)
    if cfg.data_path:
        run_cfg.data.path = cfg.data_path
    if cfg.split == "all":
        ds = load_dataset(resolve_path(run_cfg.data.path))
    else:
        parts = dict(zip(("train", "val", "test"), load_splits(run_cfg), strict=False))
        if cfg.split not in parts:
            raise ValueError(f"split must be train, val, test or all; got {cfg.split!r}")
        ds = parts[cfg.split]
    problem = Problem(
        ds,
        horizon=run_cfg.planner.horizon,
        gamma=run_cfg.planner.gamma,
        device=device,
        horizon_factor=float(run_cfg.planner.get("horizon_factor", 1.0)),
        reach_goal=bool(run_cfg.planner.get("reach_goal", False)),
        align=str(run_cfg.planner.get("align", "end")),
    )
    model, _ = load_trained(path, problem.n_channels, device)
    metrics = evaluate(
        model,
        problem,
        batch_size=int(cfg.batch_maps),
        world_gamma=world_gamma(run_cfg, ds),
        planner_kwargs=planner_kwargs(run_cfg),
        success_tolerance=float(run_cfg.trainer.get("success_tolerance", 0.1)),
    )
    if isinstance(ds, LatticeDataset) and int(cfg.driving.episodes) > 0:
        metrics.update(drive(model, ds, cfg, path.parent.parent))
    metrics["checkpoint"] = str(path)
    metrics["split"] = cfg.split
    out = Path(cfg.out) if cfg.out else path.parent.parent / f"eval_{cfg.split}.json"
    out.write_text(json.dumps(metrics, indent=2))
    for k, v in metrics.items():
        print(f"{k:24s} {v:.4f}" if isinstance(v, float) else f"{k:24s} {v}")
    print(f"written to {out}")
    return metrics


def drive(model, ds: LatticeDataset, cfg: DictConfig, run_dir: Path) -> dict:
    """Closed-loop driving against the baselines, a recorded episode and reward-per-feature plots,
    logged to the run's TensorBoard; returns flat metrics (driving/<policy>/<metric>)."""
    from deep_irl.eval import driving
    from deep_irl.training.tb import Logger

    d = cfg.driving
    results = driving.closed_loop(model, int(d.episodes), int(d.seed), tuple(d.baselines))
    flat = {
        f"driving/{p}/{k}": v
        for p, res in results.items()
        for k, v in res.items()
        if isinstance(v, (int, float)) and not isinstance(v, bool)
    }
    ranking = driving.reward_ranking(model, ds)
    flat.update({f"ranking/{f}/{k}": v for f, r in ranking.items() for k, v in r.items()})
    logger = Logger(str(run_dir / "tb"))
    logger.scalars({k: float(v) for k, v in flat.items()}, 0)
    logger.figure("reward/per_feature", driving.reward_feature_figure(model, ds), 0)
    if d.record:
        frames = driving.record_learned_episode(model, seed=int(d.seed))
        logger.video("driving/learned_episode", frames, 0)
        flat["driving/recorded_frames"] = int(len(frames))
    logger.close()
    return flat


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="eval")
def main(cfg: DictConfig) -> None:
    run_eval(cfg)


if __name__ == "__main__":
    main()
