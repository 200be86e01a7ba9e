"""The training app: ``deep-irl-train`` (Hydra). ``train(cfg)`` does the work and is what tests call.

One run: load the dataset, split it by map, build the reward network (normalisation fitted on
the training maps), then either

* ``trainer.algorithm=maxent``: Deep MaxEnt IRL. Each step samples ``batch_maps`` training maps,
  computes their rewards, and descends ``maxent_loss`` (gradient = expected - expert
  visitations, averaged over maps) through the network; or
* ``trainer.algorithm=apprenticeship``: Abbeel & Ng's projection method with a linear reward.

The run directory (Hydra's, or ``paths.run_dir``) receives ``config.yaml`` (resolved),
``checkpoints/last.safetensors``, ``metrics.json`` and TensorBoard events under ``tb/``.
``trainer.resume=true`` continues from ``checkpoints/last.safetensors`` to the same result as an
uninterrupted run.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from deep_irl.data import GridDataset, LatticeDataset, load_dataset
from deep_irl.eval.evaluate import evaluate
from deep_irl.planning import demo_log_likelihood, expected_visitation, maxent_loss, soft_value_iteration
from deep_irl.rewards import RewardNet
from deep_irl.training import distributed
from deep_irl.training.apprenticeship import apprenticeship_learning
from deep_irl.training.checkpoint import load_checkpoint, save_checkpoint
from deep_irl.training.problem import Problem
from deep_irl.training.tb import Logger

log = logging.getLogger("deep_irl.train")
PROJECT_ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------- building blocks
def resolve_path(p: str | os.PathLike) -> Path:
    """Relative paths are relative to the project root (where conf/ and data/ live)."""
    p = Path(os.path.expanduser(str(p)))
    return p if p.is_absolute() else PROJECT_ROOT / p


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("trainer.device=cuda but no CUDA device is available; use cpu or auto")
    return dev


def load_splits(cfg: DictConfig) -> tuple[GridDataset | LatticeDataset, ...]:
    """The dataset's train / val / test parts (split by map or map group), optionally reduced."""
    ds = load_dataset(resolve_path(cfg.data.path))
    max_maps = cfg.data.get("max_maps")
    if max_maps:
        ds = ds.subset(range(min(int(max_maps), ds.n_maps)))
    parts = ds.split(list(cfg.data.split), seed=int(cfg.data.split_seed))
    train = parts[0]
    per_map = cfg.data.get("demos_per_map")
    if per_map:
        train = limit_demos(train, int(per_map), seed=int(cfg.data.split_seed))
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


def build_model(cfg: DictConfig, problem: Problem) -> RewardNet:
    model = hydra.utils.instantiate(cfg.model, in_channels=problem.n_channels)
    mask = problem.mdp.state_mask
    model.fit_normalization(problem.features, mask)
    return model


def world_gamma(cfg: DictConfig, dataset) -> float | None:
    g = cfg.data.get("world_gamma")
    if g is None:
        g = dataset.meta.get("gamma")
    return None if g is None else float(g)


def planner_kwargs(cfg: DictConfig) -> dict:
    return {"method": cfg.planner.method, "compile": bool(cfg.planner.compile)}


def run_dir_of(cfg: DictConfig) -> Path:
    if cfg.paths.get("run_dir"):
        return resolve_path(cfg.paths.run_dir)
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except ValueError as e:  # not inside @hydra.main and no paths.run_dir
        raise ValueError("set paths.run_dir when calling train() outside the Hydra app") from e


# ---------------------------------------------------------------------- training
def train(cfg: DictConfig) -> tuple[dict, dict]:
    """Train one model as configured; returns (metrics, objects)."""
    job = distributed.from_env()
    if job.enabled and not cfg.paths.get("run_dir"):
        raise ValueError(
            "data-parallel runs need one run directory for all processes: pass paths.run_dir=<dir> "
            "(and hydra.run.dir=<dir>), since ${now} resolves per process"
        )
    run_dir = run_dir_of(cfg)
    ckpt_dir = run_dir / "checkpoints"
    last_ckpt = ckpt_dir / "last.safetensors"
    resolved = OmegaConf.to_container(cfg, resolve=True)
    if job.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))

    # --- seeding (one block; batch sampling uses its own numpy Generator) ---
    seed = int(cfg.seed)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    torch.set_num_threads(int(cfg.trainer.get("threads") or torch.get_num_threads()))

    job, device = distributed.setup(resolve_device(cfg.trainer.device))
    train_ds, val_ds, test_ds = load_splits(cfg)
    horizon = cfg.planner.horizon
    gamma = cfg.planner.gamma
    problems = {
        name: Problem(
            ds,
            horizon=horizon,
            gamma=gamma,
            device=device,
            horizon_factor=float(cfg.planner.get("horizon_factor", 1.0)),
            reach_goal=bool(cfg.planner.get("reach_goal", False)),
            align=str(cfg.planner.get("align", "end")),
        )
        for name, ds in (("train", train_ds), ("val", val_ds), ("test", test_ds))
        if ds.n_maps > 0 and len(ds) > 0
    }
    train_p = problems["train"]
    model = build_model(cfg, train_p).to(device)
    wg = world_gamma(cfg, train_ds)
    kw = planner_kwargs(cfg)
    logger = Logger(str(run_dir / "tb") if cfg.logger.enabled and job.is_main else None)
    tcfg = cfg.trainer
    log.info(
        "run dir %s | %s | train %s maps / %s demos",
        run_dir,
        type(model).__name__,
        train_p.n_maps,
        len(train_p.demos),
    )

    history: list[dict] = []
    t_start = time.perf_counter()
    if tcfg.algorithm == "apprenticeship":
        if job.enabled:
            raise ValueError("the apprenticeship baseline runs in one process; launch it without torchrun")
        history = apprenticeship_learning(
            model,
            train_p,
            planner=tcfg.apprenticeship.planner,
            iterations=int(tcfg.apprenticeship.iterations),
            tol=float(tcfg.apprenticeship.tol),
            reward_norm=float(tcfg.apprenticeship.reward_norm),
            plan_kwargs=kw,
            log=logger.scalars,
        )
        step = len(history)
        save_checkpoint(last_ckpt, model, None, config=resolved, step=step, rng=rng)
    elif tcfg.algorithm == "maxent":
        optimizer = hydra.utils.instantiate(cfg.optim, params=model.parameters())
        step = 0
        if tcfg.resume and last_ckpt.exists():
            meta = load_checkpoint(last_ckpt, model, optimizer, rng)
            step = int(meta["step"])
            history = meta["extra"].get("history", [])
            log.info("resumed from %s at step %d", last_ckpt, step)
        if job.enabled and int(tcfg.batch_maps) % job.world_size:
            raise ValueError(
                f"trainer.batch_maps={tcfg.batch_maps} must be a multiple of the {job.world_size} processes "
                "(equal shares make the averaged gradient the whole batch's)"
            )
        ddp_model = distributed.wrap(model, job, device)
        step = _maxent_loop(
            cfg, ddp_model, optimizer, problems, rng, step, logger, last_ckpt, resolved, history, wg, job
        )
    else:
        raise ValueError(f"trainer.algorithm must be 'maxent' or 'apprenticeship', got {tcfg.algorithm!r}")
    train_seconds = time.perf_counter() - t_start
    if not job.is_main:  # rank 0 evaluates and writes; the others are done
        job.barrier()
        job.close()
        return {"steps": step, "rank": job.rank}, {"model": model, "problems": problems, "run_dir": run_dir}

    # --- final evaluation on the held-out maps ---
    metrics: dict = {"steps": step, "train_seconds": train_seconds, "run_dir": str(run_dir)}
    for name in ("val", "test"):
        if name in problems:
            res = evaluate(
                model,
                problems[name],
                batch_size=int(tcfg.eval_batch_maps),
                world_gamma=wg,
                planner_kwargs=kw,
                success_tolerance=float(tcfg.success_tolerance),
            )
            metrics.update({f"{name}/{k}": v for k, v in res.items()})
    if "train" in problems and tcfg.get("eval_train", True):
        res = evaluate(
            model,
            train_p,
            batch_size=int(tcfg.eval_batch_maps),
            world_gamma=wg,
            paths=False,
            planner_kwargs=kw,
        )
        metrics.update({f"train/{k}": v for k, v in res.items()})
    logger.scalars({k: v for k, v in metrics.items() if isinstance(v, float) and "/" in k}, step)
    logger.hparams(_flat_hparams(cfg), {k: v for k, v in metrics.items() if k.startswith(("val/", "test/"))})
    logger.close()
    tmp = run_dir / "metrics.json.tmp"
    tmp.write_text(json.dumps({"metrics": metrics, "history": history[-200:]}, indent=2, default=float))
    tmp.replace(run_dir / "metrics.json")
    _print_summary(metrics, run_dir, last_ckpt, logger.log_dir)
    job.barrier()
    job.close()
    return metrics, {"model": model, "problems": problems, "run_dir": run_dir, "history": history}


def _maxent_loop(
    cfg, model, optimizer, problems, rng, step, logger, last_ckpt, resolved, history, wg, job=None
) -> int:
    """Deep MaxEnt IRL steps until ``trainer.steps``; ``model`` may be DDP-wrapped (``job``)."""
    job = job or distributed.Dist()
    net = distributed.unwrap(model)
    tcfg = cfg.trainer
    train_p = problems["train"]
    kw = planner_kwargs(cfg)
    n_steps = int(tcfg.steps)
    batch_maps = min(int(tcfg.batch_maps), train_p.n_maps)
    image_maps = problems.get("val", train_p)
    t_last, s_last = time.perf_counter(), step
    objective_kind = tcfg.get("objective", "visitation")
    if objective_kind not in ("visitation", "likelihood"):
        raise ValueError(f"trainer.objective must be 'visitation' or 'likelihood', got {objective_kind!r}")
    while step < n_steps:
        idx = np.sort(rng.choice(train_p.n_maps, size=batch_maps, replace=False))  # same on every rank
        batch = train_p.batch(job.share(idx))
        t0 = time.perf_counter()
        reward = model(batch.features)
        if objective_kind == "visitation":
            loss, details = maxent_loss(
                batch.mdp,
                reward,
                batch.expert,
                batch.starts,
                reduction="mean",
                return_details=True,
                **batch.plan_kwargs,
                **kw,
            )
        else:  # the exact demonstration likelihood, by autograd through log-space soft VI
            plan = soft_value_iteration(batch.mdp, reward, method="log", **batch.plan_kwargs)
            ll = demo_log_likelihood(batch.mdp, reward, batch.demos, plan=plan, **batch.plan_kwargs)
            w = batch.demos.weights(batch.size).to(ll.dtype)  # mean over each map's demonstrations
            loss = -(ll * w).sum() / batch.size
            with torch.no_grad():
                details = {"plan": plan, "visitation": expected_visitation(batch.mdp, plan, batch.starts)}
        objective = loss
        if tcfg.get("reward_l2"):
            # MaxEnt IRL's loss is unbounded below when sampled expert visitations are not any
            # policy's (stochastic dynamics): a small penalty on reward size keeps it bounded.
            mask = (
                batch.mdp.state_mask.unsqueeze(1)
                if reward.ndim > batch.mdp.state_mask.ndim
                else batch.mdp.state_mask
            )
            sq = (reward * mask).pow(2).flatten(1).sum(1) / mask.flatten(1).sum(1)
            objective = loss + float(tcfg.reward_l2) * sq.mean()
        optimizer.zero_grad(set_to_none=True)
        objective.backward()
        grad_norm = float(
            torch.nn.utils.clip_grad_norm_(model.parameters(), float(tcfg.grad_clip or math.inf))
        )
        optimizer.step()
        step += 1
        dt = time.perf_counter() - t0
        with torch.no_grad():
            l1 = float((details["visitation"] - batch.expert).abs().flatten(1).sum(1).mean())
        row = {"step": step, "loss": float(loss.detach()), "visitation_l1": l1, "grad_norm": grad_norm}
        history.append(row)
        logger.scalars(
            {
                f"losses/{objective_kind}": row["loss"],
                "train/visitation_l1": l1,
                "train/grad_norm": grad_norm,
                "planner/iterations": float(details["plan"].iterations),
                "planner/partition_form": float(details["plan"].method == "partition"),
                "time/seconds_per_step": dt,
            },
            step,
        )
        if not job.is_main:
            continue  # rank 0 evaluates, logs and checkpoints
        if tcfg.eval_every and (step % int(tcfg.eval_every) == 0 or step == n_steps) and "val" in problems:
            res = evaluate(
                net,
                problems["val"],
                batch_size=int(tcfg.eval_batch_maps),
                world_gamma=wg,
                paths=step == n_steps or bool(tcfg.get("eval_paths", False)),
                planner_kwargs=kw,
                success_tolerance=float(tcfg.success_tolerance),
            )
            logger.scalars({f"val/{k}": v for k, v in res.items() if isinstance(v, float)}, step)
            row.update({f"val/{k}": v for k, v in res.items()})
        if tcfg.image_every and (step % int(tcfg.image_every) == 0 or step == n_steps):
            _log_images(net, image_maps, int(tcfg.image_maps), logger, step, kw)
        if tcfg.checkpoint_every and (step % int(tcfg.checkpoint_every) == 0 or step == n_steps):
            save_checkpoint(
                last_ckpt,
                net,
                optimizer,
                config=resolved,
                step=step,
                rng=rng,
                extra={"history": history[-500:]},
            )
        if tcfg.log_every and (step % int(tcfg.log_every) == 0 or step == n_steps):
            now = time.perf_counter()
            rate = (step - s_last) / max(now - t_last, 1e-9)
            eta = (n_steps - step) / max(rate, 1e-9)
            extra = "".join(
                f" {k} {v:.4g}" for k, v in row.items() if k.startswith("val/") and isinstance(v, float)
            )
            log.info(
                "step %d/%d loss %.4f visit-L1 %.3f |grad| %.3g %.2f steps/s eta %.0fs%s",
                step,
                n_steps,
                row["loss"],
                l1,
                grad_norm,
                rate,
                eta,
                extra,
            )
            t_last, s_last = now, step
    return step


@torch.no_grad()
def _log_images(model, problem: Problem, n: int, logger: Logger, step: int, kw: dict) -> None:
    """Reward, value, expert and expected visitation maps of the first ``n`` maps with demonstrations."""
    if logger.writer is None or problem.kind != "grid":
        return
    from deep_irl.planning import expected_visitation, soft_value_iteration

    maps = sorted(set(problem.demos.batch.tolist()))[:n]
    b = problem.batch(maps)
    reward = model(b.features)
    plan = soft_value_iteration(b.mdp, reward, **b.plan_kwargs, **kw)
    D = expected_visitation(b.mdp, plan, b.starts)
    v0 = plan.state_values(0) if b.horizon is not None else plan.values
    v0 = v0.masked_fill(~torch.isfinite(v0), 0.0)
    for i, m in enumerate(maps):
        mask = b.mdp.state_mask[i].cpu().numpy()
        for name, arr in (
            ("reward", reward),
            ("value", v0),
            ("expert_visitation", b.expert),
            ("expected_visitation", D),
        ):
            logger.image(f"maps/{m}/{name}", arr[i].cpu().numpy(), step, mask)


def _flat_hparams(cfg: DictConfig) -> dict:
    flat = {}
    for group in ("model", "optim", "planner", "trainer", "data"):
        for k, v in OmegaConf.to_container(cfg[group], resolve=True).items():
            if not isinstance(v, (dict, list)):
                flat[f"{group}.{k}"] = v
    flat["seed"] = cfg.seed
    return flat


def _print_summary(metrics: dict, run_dir: Path, ckpt: Path, tb_dir: str | None) -> None:
    keys = [k for k in metrics if k.startswith("test/") and isinstance(metrics[k], float)]
    if not keys:
        keys = [k for k in metrics if k.startswith("val/") and isinstance(metrics[k], float)]
    print("\nheld-out metrics:")
    for k in keys:
        print(f"  {k:28s} {metrics[k]:.4f}")
    print(f"run directory:  {run_dir}")
    print(f"checkpoint:     {ckpt}")
    if tb_dir:
        print(f"tensorboard:    tensorboard --logdir {tb_dir}")


CONF_DIR = str(PROJECT_ROOT / "conf")


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="train")
def main(cfg: DictConfig) -> float | None:
    """Entry point of ``deep-irl-train``; returns the metric a sweeper optimises."""
    metrics, _ = train(cfg)
    target = cfg.get("optimized_metric")
    if not target:
        return None
    value = float(metrics.get(target, float("nan")))
    if not math.isfinite(value):
        # Optuna rejects NaN and then fails the whole study; a raised error is one failed trial.
        raise ValueError(f"optimized_metric {target!r} is {value} for this run (diverged, or not computed)")
    return value


if __name__ == "__main__":
    main()
