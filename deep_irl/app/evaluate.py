"""``deep-irl-eval``: evaluate a trained checkpoint on a dataset split (Hydra app).

    deep-irl-eval ckpt=outputs/train/navigation/<run>            # the run's own test split
    deep-irl-eval ckpt=<run>/checkpoints/last.safetensors split=val
    deep-irl-eval ckpt=<run> data_path=other.npz split=all        # another dataset, all maps

Prints the metrics and writes them to ``<run dir>/eval_<split>.json`` (or ``out``). TTC-lattice
(highway) runs are also driven closed loop in highway-env, with progress lines.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig

from deep_irl.app.commands import run_command
from deep_irl.app.common import (
    CONF_DIR,
    checkpoint_path,
    display_path,
    load_data,
    load_splits,
    load_trained,
    planner_spec,
    problem_from_cfg,
    resolve_device,
    resolve_path,
    run_config,
    run_dir_of_checkpoint,
    world_gamma,
)
from deep_irl.app.config import EVAL_RULES, ConfigError, check_config
from deep_irl.app.overrides import start_command
from deep_irl.data import TTCLatticeDataset
from deep_irl.data.rules import LATTICE_RULES
from deep_irl.eval.split_metrics import evaluate_split
from deep_irl.files import atomic_write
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
    # The model first: data with other channels (data_path=) is refused naming both channel lists,
    # before the run's planner rules judge data they were never meant for.
    model, _ = load_trained(
        path,
        len(ds.feature_names),
        device,
        feature_names=list(ds.feature_names),
        **ds.model_kwargs,
    )
    problem = problem_from_cfg(ds, planner_spec(run_cfg.planner, "deep-irl-eval"), device)
    metrics = evaluate_split(
        model,
        problem,
        batch_size=int(cfg.batch_maps),
        world_gamma=world_gamma(run_cfg, ds),
        success_tolerance=float(run_cfg.trainer.get("success_tolerance", 0.1)),
    )
    run_dir = run_dir_of_checkpoint(path)
    if isinstance(ds, TTCLatticeDataset) and int(cfg.driving.episodes) > 0:
        metrics.update(drive(model, ds, cfg, run_dir, run_cfg))
    metrics["checkpoint"] = str(path)
    metrics["split"] = cfg.split
    out = resolve_path(cfg.out) if cfg.out else run_dir / f"eval_{cfg.split}.json"
    with atomic_write(out) as tmp:
        Path(tmp).write_text(json.dumps(metrics, indent=2))
    for k, v in metrics.items():
        print(f"{k:24s} {v:.4f}" if isinstance(v, float) else f"{k:24s} {v}")
    print(f"written to {display_path(out)}")
    return metrics


def driving_settings(d: DictConfig, ds: TTCLatticeDataset):
    """(HighwaySettings, expert style) for closed-loop driving: the dataset's env id and config
    (meta.env_id / env_config), overridden by driving.env_id / density / simulation_frequency /
    lanes_count / vehicles_count; the traffic features on when the dataset has them; the lattice
    rules the dataset was collected with (meta.collisions / meta.lane_changes, highway-env's before
    they were recorded); the style from driving.style or meta.style."""
    from deep_irl.envs.highway import DRIVER_FEATURE_NAMES, EXPERT_SETTINGS, HighwaySettings

    meta = ds.meta or {}
    config = dict(meta.get("env_config") or EXPERT_SETTINGS.config)
    if d.get("density") is not None:
        config["vehicles_density"] = float(d.density)
    if d.get("simulation_frequency") is not None:
        config["simulation_frequency"] = int(d.simulation_frequency)
    for key in ("lanes_count", "vehicles_count"):  # highway-env's own config keys
        if d.get(key) is not None:
            config[key] = int(d[key])
    settings = HighwaySettings(
        env_id=str(d.get("env_id") or meta.get("env_id") or EXPERT_SETTINGS.env_id),
        config=config,
        horizon_s=float(meta.get("horizon_s") or EXPERT_SETTINGS.horizon_s),
        traffic=tuple(ds.feature_names) == DRIVER_FEATURE_NAMES,
        collisions=str(meta.get("collisions") or LATTICE_RULES["collisions"]),
        lane_changes=str(meta.get("lane_changes") or LATTICE_RULES["lane_changes"]),
        max_steps=None if d.get("max_steps") is None else int(d.max_steps),
    )
    return settings, str(d.get("style") or meta.get("style") or "vi")


def learned_driving(d: DictConfig, run_cfg: DictConfig) -> dict:
    """The learned reward's planner settings, :class:`~deep_irl.envs.policies.TTCPlanner`'s
    ``choice``, ``collision_cost`` and ``temperature``: each from ``driving.<key>`` (checked by
    EVAL_RULES), else the run's own (``driving`` of its experiment), else greedy, 0 and 1."""
    own = run_cfg.get("driving") or {}

    def pick(key: str, default):
        value = d.get(key)
        value = own.get(key) if value is None else value
        return default if value is None else value

    return {
        "choice": str(pick("choice", "greedy")),
        "collision_cost": float(pick("collision_cost", 0.0)),
        "temperature": float(pick("temperature", 1.0)),
    }


def drive(model, ds: TTCLatticeDataset, cfg: DictConfig, run_dir: Path, run_cfg: DictConfig) -> dict:
    """Closed-loop driving against the baselines, a recorded episode and reward-per-feature plots,
    logged to the run's TensorBoard; returns flat metrics (driving/<policy>/<metric>). The ``bc``
    baseline is behaviour cloning fitted on the run's own training split with the run's seed."""
    from deep_irl.envs.demos import EVAL_SEEDS_START
    from deep_irl.eval import driving

    d = cfg.driving
    settings, style = driving_settings(d, ds)
    seed = EVAL_SEEDS_START if d.seed is None else int(d.seed)
    log.info(
        "driving %s (%s) for %d episodes from seed %d; expert: %s",
        settings.env_id,
        ", ".join(f"{k}={v}" for k, v in settings.config.items()),
        int(d.episodes),
        seed,
        style,
    )
    baselines = tuple(str(b) for b in d.baselines)
    unknown = sorted(set(baselines) - set(driving.BASELINES))
    if unknown:
        raise ConfigError(
            f"deep-irl-eval: driving.baselines has {', '.join(unknown)}; expected any of {', '.join(driving.BASELINES)}"
        )
    classifier = None
    if "bc" in baselines:
        from deep_irl.training.bc import train_classifier

        log.info("fitting behaviour cloning on the run's training split (seed %d)", int(run_cfg.seed))
        classifier = train_classifier(load_splits(run_cfg)[0], seed=int(run_cfg.seed))
    learned = learned_driving(d, run_cfg)
    log.info(
        "the learned reward drives with %s",
        ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in learned.items()),
    )
    results = driving.closed_loop(
        model,
        int(d.episodes),
        seed,
        baselines,
        progress=log.info,
        settings=settings,
        style=style,
        classifier=classifier,
        **learned,
    )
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
        frames = driving.record_learned_episode(model, seed=seed, settings=settings, **learned)
        logger.video("driving/learned_episode", frames, 0)
        flat["driving/recorded_frames"] = int(len(frames))
    logger.close()
    return flat


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="eval")
def _hydra_main(cfg: DictConfig) -> None:
    run_command(run_eval, cfg, log)


def main() -> None:
    """Entry point of ``deep-irl-eval``."""
    start_command("deep-irl-eval", "eval", log)
    _hydra_main()


if __name__ == "__main__":
    main()
