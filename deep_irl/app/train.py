"""``deep-irl-train`` (Hydra) and :func:`train`, the same run from Python.

One run: check the config, load the dataset and split it by map, build the reward network
(normalisation fitted on the training maps), fit it (:mod:`deep_irl.training.loop`; or the
apprenticeship baseline), then evaluate it on the held-out maps (:mod:`deep_irl.eval`).
Everything of one run lands in one run directory, Hydra's (``hydra.run.dir=DIR``, default
``outputs/train/<experiment>/seed<seed>_<time>`` under the current directory):
``config.yaml`` (resolved), ``checkpoints/last.safetensors`` (and ``best.safetensors``, the
lowest validation NLL so far), ``metrics.json``, TensorBoard events under ``tb/``, and
``run.lock`` while it runs. ``trainer.resume=true`` with the same ``hydra.run.dir`` continues
from the checkpoint to the same result as an uninterrupted run; a directory that holds a run is
refused without ``trainer.resume`` or ``overwrite=true`` (:mod:`deep_irl.app.rundir`).

From a notebook::

    import deep_irl
    result = deep_irl.train(["experiment=objectworld", "trainer.steps=50"], run_dir="runs/ow")
    result.metrics["test/evd"], result.model
"""

from __future__ import annotations

import json
import logging
import math
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict

from deep_irl.app import rundir
from deep_irl.app.commands import EXIT_BAD_INPUT, USER_ERRORS, run_command, user_message
from deep_irl.app.common import (
    CONF_DIR,
    canonical_path,
    display_path,
    instantiate_model,
    load_splits,
    planner_spec,
    problem_from_cfg,
    resolve_device,
    world_gamma,
)
from deep_irl.app.config import TRAIN_RULES, ConfigError, check_config, check_data_choice
from deep_irl.app.overrides import check_overrides, print_error, start_command
from deep_irl.data import Problem
from deep_irl.data.augment import GROUPS
from deep_irl.eval.split_metrics import evaluate_split
from deep_irl.files import atomic_write
from deep_irl.rewards import RewardNet
from deep_irl.training import distributed
from deep_irl.training.apprenticeship import apprenticeship_learning
from deep_irl.training.checkpoint import load_checkpoint, read_metadata, save_checkpoint
from deep_irl.training.loop import FitSettings, TrainingDiverged, fit_maxent
from deep_irl.training.tb import Logger

log = logging.getLogger("deep_irl.train")


@dataclass
class TrainResult:
    """What a run returns: its metrics, the trained network, the problems it used, where it wrote."""

    metrics: dict
    model: RewardNet
    problems: dict[str, Problem]
    run_dir: Path
    history: list


def build_model(cfg: DictConfig, problem: Problem) -> RewardNet:
    """The configured reward network, its feature normalisation fitted on ``problem``'s maps."""
    model = instantiate_model(cfg.model, problem.n_channels, problem.dataset.model_kwargs)
    model.fit_normalization(problem.features, problem.mdp.state_mask)
    return model


def fit_settings(cfg: DictConfig) -> FitSettings:
    t = cfg.trainer
    return FitSettings(
        steps=int(t.steps),
        batch_maps=int(t.batch_maps),
        objective=str(t.get("objective", "visitation")),
        reward_l2=float(t.get("reward_l2") or 0.0),
        grad_clip=None if t.grad_clip is None else float(t.grad_clip),
        eval_every=int(t.eval_every),
        eval_paths=bool(t.get("eval_paths", False)),
        log_every=int(t.log_every),
        image_every=int(t.image_every),
        image_maps=int(t.image_maps),
        checkpoint_every=int(t.checkpoint_every),
        lr=float(cfg.optim.lr),
        lr_schedule=str(t.get("lr_schedule", "constant")),
        lr_min_factor=float(t.get("lr_min_factor", 0.1)),
        warmup_steps=int(t.get("warmup_steps", 0)),
        early_stop_patience=int(t.get("early_stop_patience", 0)),
        track_visitation=bool(t.get("track_visitation", True)),
        diverge_factor=float(t.get("diverge_factor", 2.0)),
        diverge_patience=int(t.get("diverge_patience", 2)),
    )


def reproduce_command(overrides: Sequence[str]) -> str:
    """The command line that reruns a run: every override it was given."""
    return " ".join(["deep-irl-train", *(shlex.quote(o) for o in overrides)])


# ---------------------------------------------------------------------- the run
def run(cfg: DictConfig, run_dir: str | Path, overrides: Sequence[str] = ()) -> TrainResult:
    """Train one model as configured into ``run_dir``; ``overrides`` are recorded for the card.

    Raises :class:`~deep_irl.app.config.ConfigError` (a bad value; :class:`~deep_irl.app.rundir.RunDirError`
    for the run directory's rules), :class:`~deep_irl.data.DatasetError`,
    :class:`~deep_irl.training.checkpoint.CheckpointError` and
    :class:`~deep_irl.training.loop.TrainingDiverged` (checkpoints on disk stay the last finite ones).
    """
    check_config(cfg, TRAIN_RULES)
    planner = planner_spec(cfg.planner)
    with open_dict(cfg):
        cfg.data.path = canonical_path(cfg.data.path)
        if cfg.data.get("primitives"):  # recorded like data.path: valid from any folder
            cfg.data.primitives = canonical_path(cfg.data.primitives)
    job = distributed.from_env()
    run_dir = Path(run_dir).resolve()
    lock = rundir.RunLock(run_dir)
    if job.is_main:
        lock.acquire()  # one process per run directory (data-parallel: rank 0 holds it for the job)
    try:
        return _run_locked(cfg, planner, run_dir, overrides, job)
    finally:
        lock.release()


def _run_locked(cfg: DictConfig, planner, run_dir: Path, overrides: Sequence[str], job) -> TrainResult:
    ckpt_dir = run_dir / "checkpoints"
    last_ckpt = ckpt_dir / "last.safetensors"
    best_ckpt = ckpt_dir / "best.safetensors"
    if cfg.trainer.algorithm == "apprenticeship" and planner.align == "start":
        # Measured: with prefixes the baseline stopped at its first iteration with a zero reward.
        raise ConfigError(
            "trainer.algorithm=apprenticeship matches the feature counts of whole trajectories, but "
            "planner.align=start makes each demonstration a prefix of a longer planned one (the "
            "ObjectWorld / BinaryWorld presets do); add planner.align=end planner.horizon=demos "
            "planner.gamma=null"
        )
    resolved = OmegaConf.to_container(cfg, resolve=True)
    provenance = {"overrides": list(overrides), "reproduce": reproduce_command(overrides)}
    resume = rundir.resume_mode(cfg.trainer.resume)
    start = rundir.prepare(run_dir, resolved, resume, bool(cfg.get("overwrite", False)), job.is_main)
    if start.checkpoint is not None and cfg.trainer.algorithm == "apprenticeship":
        raise ConfigError(
            f"{start.checkpoint}: the apprenticeship baseline does not resume (it runs in one go); "
            "rerun it with overwrite=true or in another hydra.run.dir"
        )
    if job.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        with atomic_write(run_dir / "config.yaml") as tmp:
            Path(tmp).write_text(OmegaConf.to_yaml(cfg, resolve=True))

    # --- seeding (one block; batch sampling uses its own numpy Generator) ---
    seed = int(cfg.seed)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    torch.set_num_threads(int(cfg.trainer.get("threads") or torch.get_num_threads()))

    job, device = distributed.setup(resolve_device(cfg.trainer.device, "trainer.device"))
    splits = dict(zip(("train", "val", "test"), load_splits(cfg), strict=False))
    problems = {
        name: problem_from_cfg(ds, planner, device)
        for name, ds in splits.items()
        if ds.n_maps > 0 and len(ds) > 0
    }
    if "train" not in problems:
        raise ConfigError(f"{cfg.data.path}: the training split holds no demonstrations; check data.split")
    train_p = problems["train"]
    model = build_model(cfg, train_p).to(device)
    wg = world_gamma(cfg, splits["train"])
    logger = Logger(str(run_dir / "tb") if cfg.logger.enabled and job.is_main else None)
    tcfg = cfg.trainer
    # Recorded maps and demonstrations: augmented copies (data.augment) are counted apart.
    copies = len(GROUPS[cfg.data.get("augment") or "none"])
    trained_on = {
        "train_maps": train_p.n_maps // copies,
        "train_demos": len(train_p.demos) // copies,
        "augment": cfg.data.get("augment") or "none",
        "augmented_copies": copies,
        "feature_names": train_p.feature_names,
    }
    extra = {"provenance": provenance, "trained_on": trained_on}
    log.info(
        "run dir %s | %s | train %d maps / %d demos%s",
        display_path(run_dir),
        type(model).__name__,
        trained_on["train_maps"],
        trained_on["train_demos"],
        f" (x{copies} by data.augment={trained_on['augment']})" if copies > 1 else "",
    )

    def evaluate_on(net, problem: Problem, paths: bool = True) -> dict:
        return evaluate_split(
            net,
            problem,
            batch_size=int(tcfg.eval_batch_maps),
            world_gamma=wg,
            paths=paths,
            success_tolerance=float(tcfg.success_tolerance),
        )

    history: list[dict] = []
    best = {"step": None, "val/nll": math.inf}
    t_start = time.perf_counter()
    if tcfg.algorithm == "apprenticeship":
        if job.enabled:
            raise ConfigError("the apprenticeship baseline runs in one process; launch it without torchrun")
        history = apprenticeship_learning(
            model,
            train_p,
            policy=tcfg.apprenticeship.policy,
            iterations=int(tcfg.apprenticeship.iterations),
            tol=float(tcfg.apprenticeship.tol),
            reward_norm=float(tcfg.apprenticeship.reward_norm),
            log=logger.scalars,
        )
        step = len(history)
        save_checkpoint(last_ckpt, model, None, config=resolved, step=step, rng=rng, extra=extra)
    else:
        optimizer = hydra.utils.instantiate(cfg.optim, params=model.parameters())
        step = 0
        if start.checkpoint is not None:
            meta = load_checkpoint(start.checkpoint, model, optimizer, rng)
            step = int(meta["step"])
            history = meta["extra"].get("history", [])
            old_lr = float(meta["config"]["optim"]["lr"])
            if old_lr != float(cfg.optim.lr):  # the loop sets every step's lr from the config's
                log.info(
                    "optim.lr %g -> %g from step %d (the checkpoint's is replaced)",
                    old_lr,
                    cfg.optim.lr,
                    step,
                )
            best.update(meta["extra"].get("best", {}))  # the untrained model's val/nll too
            if best_ckpt.exists():
                best.update(read_metadata(best_ckpt)["extra"].get("best", {}))
            log.info("resumed from %s at step %d", display_path(start.checkpoint), step)
        if job.enabled and int(tcfg.batch_maps) % job.world_size:
            raise ConfigError(
                f"trainer.batch_maps={tcfg.batch_maps} must be a multiple of the {job.world_size} processes "
                "(equal shares make the averaged gradient the whole batch's)"
            )

        def save(path: Path, at_step: int, hist: list) -> None:
            save_checkpoint(
                path,
                model,
                optimizer,
                config=resolved,
                step=at_step,
                rng=rng,
                extra={**extra, "history": hist[-500:], "best": dict(best)},
            )

        val_p = problems.get("val")
        settings = fit_settings(cfg)
        if (
            start.checkpoint is None
            and job.is_main  # rank 0 alone validates
            and val_p is not None
            and settings.eval_every
            and settings.diverge_patience
        ):
            # The divergence rule's reference besides the best: a run whose validations are all far
            # worse than its untrained model has no best model to keep (docs/reliability.md).
            best["untrained_val_nll"] = float(evaluate_on(model, val_p, paths=False)["nll"])
            log.info("step 0: val/nll %.4g (the untrained model)", best["untrained_val_nll"])

        def validate(net, at_step: int, final: bool) -> dict:
            # Paths only with trainer.eval_paths: the final evaluation below plans them once, for
            # the reported model, after the last checkpoint is written.
            return evaluate_on(net, val_p, bool(tcfg.eval_paths))

        def on_best(at_step: int, nll: float) -> None:
            best.update({"step": at_step, "val/nll": nll})
            save(best_ckpt, at_step, history)

        try:
            step = fit_maxent(
                distributed.wrap(model, job, device),
                optimizer,
                train_p,
                settings,
                rng,
                step=step,
                history=history,
                logger=logger,
                validate=None if val_p is None else validate,
                image_problem=val_p or train_p,
                checkpoint=lambda s, h: save(last_ckpt, s, h),
                on_best=on_best,
                best=(best["step"], best["val/nll"]),
                untrained_nll=float(best.get("untrained_val_nll", math.inf)),
                job=job,
            )
        except TrainingDiverged as e:
            logger.close()
            raise TrainingDiverged(
                f"{e} {_after_divergence(last_ckpt, best_ckpt, e.diverged_from)}",
                e.step,
                e.loss,
                e.grad_norm,
                e.lr,
                e.settings,
                e.diverged_from,
            ) from None
    train_seconds = time.perf_counter() - t_start
    if not job.is_main:  # rank 0 evaluates and writes; the others are done
        job.barrier()
        job.close()
        return TrainResult({"steps": step, "rank": job.rank}, model, problems, run_dir, history)

    # --- final evaluation on the held-out maps (and the training maps, under their own tags) ---
    metrics: dict = {"steps": step, "train_seconds": train_seconds, "run_dir": str(run_dir), **trained_on}
    if best["step"] is not None:
        metrics["best"] = {"step": best["step"], "val/nll": best["val/nll"], "checkpoint": str(best_ckpt)}
    metrics["selected"] = {"model": "last", "step": step, "checkpoint": str(last_ckpt)}
    if tcfg.get("select", "last") == "best" and best["step"] is not None:
        load_checkpoint(best_ckpt, model, restore_torch_rng=False)
        metrics["selected"] = {"model": "best", "step": best["step"], "checkpoint": str(best_ckpt)}
        log.info(
            "the reported model is the best by validation NLL: step %d (%s)",
            best["step"],
            display_path(best_ckpt),
        )
    for name in ("val", "test"):
        if name in problems:
            metrics.update({f"{name}/{k}": v for k, v in evaluate_on(model, problems[name]).items()})
    final_tb = {k: v for k, v in metrics.items() if isinstance(v, float) and "/" in k}
    if tcfg.get("eval_train", True):
        res = evaluate_on(model, train_p, paths=False)
        metrics.update({f"train/{k}": v for k, v in res.items()})
        # The per-step tags train/* hold batch figures; the final train-set evaluation has its own.
        final_tb.update({f"final_train/{k}": v for k, v in res.items() if isinstance(v, float)})
    logger.scalars(final_tb, step)
    logger.hparams(_flat_hparams(cfg), {k: v for k, v in metrics.items() if k.startswith(("val/", "test/"))})
    logger.close()
    with atomic_write(run_dir / "metrics.json") as tmp:
        Path(tmp).write_text(
            json.dumps({"metrics": metrics, "history": history[-200:], **extra}, indent=2, default=float)
        )
    _print_summary(metrics, run_dir, Path(metrics["selected"]["checkpoint"]), logger.log_dir)
    job.barrier()
    job.close()
    return TrainResult(metrics, model, problems, run_dir, history)


def _after_divergence(last: Path, best: Path, diverged_from: int) -> str:
    """What a diverged run kept and what works next (only the ways that work from here: no resume
    without a last checkpoint, nor from one written after the divergence began)."""
    kept, last_step = {}, None
    for p in (last, best):
        if p.exists():
            meta = read_metadata(p)
            b = meta["extra"].get("best", {})
            nll = f", val/nll {b['val/nll']:.4g}" if p == best and b.get("step") is not None else ""
            kept[p] = f"{display_path(p)} (step {meta['step']}{nll})"
            last_step = int(meta["step"]) if p == last else last_step
    if not kept:
        return (
            "Kept: no checkpoint (the run diverged before its first one). Train again with a lower "
            "learning rate: overwrite=true optim.lr=<smaller>."
        )
    text = f"Kept: {', '.join(kept.values())}."
    if best in kept:
        text += f" The best model: ckpt={display_path(best)} for deep-irl-eval and deep-irl-export."
    if last_step is not None and last_step >= diverged_from:
        text += f" ({last.name} is of step {last_step}, after the divergence began at step {diverged_from}.)"
    elif last in kept:
        return text + (
            f" Continue from {last.name} with a lower learning rate: trainer.resume=true optim.lr=<smaller>, "
            "or start again: overwrite=true optim.lr=<smaller>."
        )
    return text + " Train again with a lower learning rate: overwrite=true optim.lr=<smaller>."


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
    print(f"run directory:  {display_path(run_dir)}")
    print(f"checkpoint:     {display_path(ckpt)}")
    if tb_dir:
        print(f"tensorboard:    tensorboard --logdir {display_path(tb_dir)}")


# ---------------------------------------------------------------------- from Python
def compose_config(
    overrides: Sequence[str] = (), config_dir: str | Path | None = None, name: str = "train"
) -> DictConfig:
    """The config ``deep-irl-<name> OVERRIDES`` would run (``config_dir``: a user's config folder,
    searched before the shipped one, like ``--config-dir``), checked; without the ``hydra`` node."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    overrides = list(overrides)
    check_overrides({"dataset": "deep-irl-data"}.get(name, f"deep-irl-{name}"), name, overrides, config_dir)
    if config_dir is not None:
        overrides.append(f"hydra.searchpath=[file://{Path(config_dir).resolve()}]")
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            cfg = compose(config_name=name, overrides=overrides, return_hydra_config=True)
    finally:
        GlobalHydra.instance().clear()
    if name == "train":
        check_data_choice(overrides, dict(cfg.hydra.runtime.choices), CONF_DIR)
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg


def train(
    overrides: Sequence[str] = (), run_dir: str | Path | None = None, config_dir: str | Path | None = None
) -> TrainResult:
    """Run ``deep-irl-train OVERRIDES`` in this process, printing the same progress lines.

    ``run_dir`` defaults to ``outputs/train/<experiment>/seed<seed>_<time>`` under the current
    directory, as on the command line.
    """
    cfg = compose_config(overrides, config_dir)
    if run_dir is None:
        stamp = datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
        run_dir = Path(cfg.paths.output_dir) / cfg.task_name / cfg.experiment_name / f"seed{cfg.seed}_{stamp}"
    _console_logging()
    return run(cfg, run_dir, overrides)


def _console_logging() -> None:
    """Progress lines on the console, formatted as Hydra's, unless a console handler (the user's
    ``logging.basicConfig``, or an earlier call) already shows them."""
    logger = logging.getLogger("deep_irl")
    consoles = [
        h for lg in (logger, logging.getLogger()) for h in lg.handlers if type(h) is logging.StreamHandler
    ]
    if consoles:
        return
    h = logging.StreamHandler(sys.stdout)
    h.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))
    logger.addHandler(h)
    logger.setLevel(logging.INFO)


# ---------------------------------------------------------------------- the command
@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="train")
def _hydra_main(cfg: DictConfig) -> float | None:
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    overrides = list(hc.overrides.task)

    def start(cfg: DictConfig) -> TrainResult:
        check_data_choice(overrides, dict(hc.runtime.choices), CONF_DIR)
        if distributed.from_env().enabled and not any(
            o.startswith("hydra.run.dir=") for o in hc.overrides.hydra
        ):
            raise ConfigError(
                "data-parallel runs need one run directory for all processes: pass hydra.run.dir=<dir> "
                "(the default name holds the time, which differs between processes)"
            )
        return run(cfg, hc.runtime.output_dir, overrides)

    result = run_command(start, cfg, log)
    target = cfg.get("optimized_metric")
    if not target:
        return None
    value = float(result.metrics.get(target, float("nan")))
    if not math.isfinite(value):
        # Optuna rejects NaN and then fails the whole study; a raised error is one failed trial.
        raise ValueError(f"optimized_metric {target!r} is {value} for this run (diverged, or not computed)")
    return value


def main() -> None:
    """Entry point of ``deep-irl-train``."""
    start_command("deep-irl-train", "train", log)
    preflight(sys.argv[1:])
    _hydra_main()


_NO_RUN_FLAGS = ("-m", "--multirun", "-h", "--help", "--hydra-help", "-i", "--info", "-c", "--cfg", "-p")
_NO_RUN_PREFIXES = ("--cfg", "--info", "--package", "--shell-completion", "-sc", "--resolve")


def preflight(argv: Sequence[str]) -> None:
    """A single run into an explicit ``hydra.run.dir=DIR``: apply the run directory's rules before
    Hydra starts (Hydra writes ``DIR/.hydra/`` and appends to ``DIR/train.log`` before the run
    itself can look), so that a refused command changes nothing there. Exits 2 with the message;
    anything it cannot judge is left to the run (which checks again with the lock held)."""
    if any(a in _NO_RUN_FLAGS or a.startswith(_NO_RUN_PREFIXES) for a in argv):
        return
    if not distributed.from_env().is_main:
        # Data-parallel: rank 0 judges the directory and takes its lock; another rank checking
        # would find rank 0's lock and refuse (a race the 2-process test lost on an idle machine).
        return
    dirs = [a.split("=", 1)[1] for a in argv if a.startswith("hydra.run.dir=")]
    if not dirs or "${" in dirs[-1]:
        return  # the default directory is new (it holds the time)
    config_dir = None
    for i, a in enumerate(argv):
        if a in ("--config-dir", "-cd") and i + 1 < len(argv):
            config_dir = argv[i + 1]
        elif a.startswith("--config-dir="):
            config_dir = a.split("=", 1)[1]
    overrides = [a for a in argv if "=" in a and not a.startswith(("-", "hydra."))]
    try:
        cfg = compose_config(overrides, config_dir)
        check_config(cfg, TRAIN_RULES)
        planner_spec(cfg.planner)
        with open_dict(cfg):
            cfg.data.path = canonical_path(cfg.data.path)
        if cfg.data.get("primitives"):  # recorded like data.path: valid from any folder
            cfg.data.primitives = canonical_path(cfg.data.primitives)
        resolved = OmegaConf.to_container(cfg, resolve=True)
        resume = rundir.resume_mode(cfg.trainer.resume)
        rundir.preflight(Path(dirs[-1]).expanduser().resolve(), resolved, resume, bool(cfg.get("overwrite")))
    except USER_ERRORS as e:
        print_error(log.name, user_message(e))
        sys.exit(EXIT_BAD_INPUT)
    except Exception:  # noqa: BLE001 - not ours to judge here: Hydra reports it as usual
        return


if __name__ == "__main__":
    main()
