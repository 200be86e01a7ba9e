"""``deep-irl-eval``: evaluate a trained checkpoint on a dataset split (Hydra app).

    deep-irl-eval ckpt=outputs/train/navigation/<run>            # the run's own test split
    deep-irl-eval ckpt=<run>/checkpoints/last.safetensors split=val
    deep-irl-eval ckpt=<run> data_path=other.npz split=all        # another dataset, all maps

Prints the metrics and writes them to ``<run dir>/eval_<split>.json`` (or ``out``). Lattice
(highway) runs are also driven closed loop in highway-env, with progress lines.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from deep_irl.app.common import (
    CONF_DIR,
    checkpoint_path,
    display_path,
    load_data,
    load_splits,
    load_trained,
    planner_kwargs,
    problem_from_cfg,
    resolve_device,
    resolve_path,
    run_config,
    run_dir_of_checkpoint,
    world_gamma,
)
from deep_irl.app.config import EVAL_RULES, ConfigError, check_config
from deep_irl.data import DatasetError, LatticeDataset
from deep_irl.eval.evaluate import evaluate
from deep_irl.files import atomic_write
from deep_irl.training.checkpoint import CheckpointError
from deep_irl.training.tb import Logger

log = logging.getLogger("deep_irl.eval")


def run_eval(cfg: DictConfig) -> dict:
    """Evaluate ``cfg.ckpt`` on ``cfg.split``; returns the metrics (also written as JSON)."""
    check_config(cfg, EVAL_RULES, "deep-irl-eval")
    path = checkpoint_path(cfg.ckpt)
    run_cfg = run_config(path)
    device = resolve_device(cfg.device)
    if cfg.data_path:
        run_cfg.data.path = str(resolve_path(cfg.data_path))
    if cfg.split == "all":
        ds = load_data(run_cfg)
    else:
        parts = dict(zip(("train", "val", "test"), load_splits(run_cfg), strict=False))
        if cfg.split not in parts:
            raise ConfigError(f"deep-irl-eval: split={cfg.split} does not exist in this run's data.split")
        ds = parts[cfg.split]
    problem = problem_from_cfg(ds, run_cfg, device)
    model, _ = load_trained(
        path,
        problem.n_channels,
        device,
        feature_names=problem.feature_names,
        **getattr(ds, "model_kwargs", {}),
    )
    metrics = evaluate(
        model,
        problem,
        batch_size=int(cfg.batch_maps),
        world_gamma=world_gamma(run_cfg, ds),
        planner_kwargs=planner_kwargs(run_cfg),
        success_tolerance=float(run_cfg.trainer.get("success_tolerance", 0.1)),
    )
    run_dir = run_dir_of_checkpoint(path)
    if isinstance(ds, LatticeDataset) and int(cfg.driving.episodes) > 0:
        metrics.update(drive(model, ds, cfg, run_dir))
    metrics["checkpoint"] = str(path)
    metrics["split"] = cfg.split
    out = resolve_path(cfg.out) if cfg.out else run_dir / f"eval_{cfg.split}.json"
    with atomic_write(out) as tmp:
        Path(tmp).write_text(json.dumps(metrics, indent=2))
    for k, v in metrics.items():
        print(f"{k:24s} {v:.4f}" if isinstance(v, float) else f"{k:24s} {v}")
    print(f"written to {display_path(out)}")
    return metrics


def drive(model, ds: LatticeDataset, cfg: DictConfig, run_dir: Path) -> dict:
    """Closed-loop driving against the baselines, a recorded episode and reward-per-feature plots,
    logged to the run's TensorBoard; returns flat metrics (driving/<policy>/<metric>)."""
    from deep_irl.eval import driving

    d = cfg.driving
    results = driving.closed_loop(model, int(d.episodes), int(d.seed), tuple(d.baselines), progress=log.info)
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
        log.info("recording one episode of the learned policy")
        frames = driving.record_learned_episode(model, seed=int(d.seed))
        logger.video("driving/learned_episode", frames, 0)
        flat["driving/recorded_frames"] = int(len(frames))
    logger.close()
    return flat


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="eval")
def _hydra_main(cfg: DictConfig) -> None:
    try:
        run_eval(cfg)
    except (ConfigError, DatasetError, CheckpointError, FileNotFoundError) as e:
        log.error("%s", e)
        sys.exit(2)


def main() -> None:
    """Entry point of ``deep-irl-eval``."""
    _hydra_main()


if __name__ == "__main__":
    main()
