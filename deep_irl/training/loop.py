"""The Deep MaxEnt IRL fitting loop, with plain arguments (no config, no paths).

Each step samples ``batch_maps`` training maps, computes their rewards with the network and
descends one of two objectives through it:

* ``visitation``: :func:`deep_irl.planning.maxent_loss`, whose gradient with respect to the
  reward is exactly D - D_E (expected minus expert visitations; no graph through the planner);
* ``likelihood``: the exact negative log-likelihood of the demonstrated actions (needed when
  sampled visitations are no policy's, e.g. with slip), its gradient without a graph through the
  planner either: with a finite horizon one forward pass from signed start mass
  (:mod:`deep_irl.planning.likelihood`; memory that of the visitation objective), with
  ``horizon=None`` (discounted, stationary policy) the implicit gradient of
  :mod:`deep_irl.planning.stationary` (two visitation passes).

The caller supplies what lies above training in the data flow as callables: ``validate`` (held-out
metrics, from :mod:`deep_irl.eval`) and ``checkpoint`` (where and how to save). The loop is what
``deep-irl-train`` runs and what a notebook can call directly.

Finite or stop: every step checks the loss and the gradient norm before the update, and the
weights after it; on NaN/inf it raises :class:`TrainingDiverged` (naming the step, the loss and
the learning rate) without updating or checkpointing, so the last checkpoint on disk stays the
last finite one.

Diverging without NaN (the loss climbing to 1e7 on finite weights) is judged at the validations:
a validation NLL is *above* when it is NaN/inf or more than ``diverge_factor`` times the lower of
the best validation NLL so far and the untrained model's (``untrained_nll``); an above validation
never becomes the best, and ``diverge_patience`` of them in a row raise :class:`TrainingDiverged`
before that step's checkpoint, so the best checkpoint is the best model of the run.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from deep_irl.data import Problem
from deep_irl.planning import expected_visitation, maxent_loss, soft_value_iteration
from deep_irl.planning.checks import RewardError
from deep_irl.planning.likelihood import finite_nll
from deep_irl.planning.stationary import stationary_nll
from deep_irl.training import distributed
from deep_irl.training.tb import Logger

log = logging.getLogger("deep_irl.train")

OBJECTIVES = ("visitation", "likelihood")
SCHEDULES = ("constant", "cosine")


@dataclass
class FitSettings:
    """How to fit (``conf/trainer/default.yaml`` documents each field)."""

    steps: int
    batch_maps: int
    objective: str = "visitation"
    reward_l2: float = 0.0
    grad_clip: float | None = None
    eval_every: int = 0
    eval_paths: bool = False
    log_every: int = 25
    image_every: int = 0
    image_maps: int = 3
    checkpoint_every: int = 0
    lr: float | None = None  # the base learning rate the schedule scales (None: leave the optimiser's)
    lr_schedule: str = "constant"  # constant | cosine (to lr * lr_min_factor at the last step)
    lr_min_factor: float = 0.1
    warmup_steps: int = 0  # linear warm-up from lr / warmup_steps
    early_stop_patience: int = 0  # stop after this many validations without a better val NLL (0: never)
    # likelihood objective: also compute each batch's expected visitations (the train/visitation_l1
    # figure; one more forward pass per step, off for large maps)
    track_visitation: bool = True
    diverge_factor: float = 2.0  # a validation NLL above factor x min(best, untrained model's) is "above"
    diverge_patience: int = 2  # this many above validations in a row: the run diverged (0: never)

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.lr_schedule not in SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {SCHEDULES}, got {self.lr_schedule!r}")
        if not self.diverge_factor > 1.0:
            raise ValueError(f"diverge_factor must be > 1, got {self.diverge_factor!r}")
        if self.diverge_patience < 0:
            raise ValueError(f"diverge_patience must be >= 0, got {self.diverge_patience!r}")

    def above(self, nll: float, reference: float) -> bool:
        """The divergence rule's test of one validation NLL against its reference (the lower of
        the best validation NLL so far and the untrained model's)."""
        if not self.diverge_patience:
            return False
        return not math.isfinite(nll) or nll > self.diverge_factor * reference

    def lr_factor(self, step: int) -> float:
        """The schedule's factor for the update of step ``step + 1`` (a pure function of the step,
        so a resumed run follows the same schedule)."""
        if self.warmup_steps and step < self.warmup_steps:
            return (step + 1) / self.warmup_steps
        if self.lr_schedule == "constant":
            return 1.0
        span = max(self.steps - self.warmup_steps - 1, 1)
        t = min(max(step - self.warmup_steps, 0) / span, 1.0)
        return self.lr_min_factor + (1.0 - self.lr_min_factor) * 0.5 * (1.0 + math.cos(math.pi * t))


def validations_since(history: list, step: int | None) -> int:
    """How many validations in ``history`` came after step ``step`` (all of them when None)."""
    return sum(1 for row in history if "val/nll" in row and (step is None or row["step"] > step))


def validations_above(history: list, settings: FitSettings, reference: float) -> list[int]:
    """The steps of the validations at the end of ``history`` that are all above (the divergence
    rule; an above validation never becomes the best, so their reference is today's)."""
    steps: list[int] = []
    for row in reversed(history):
        if "val/nll" not in row:
            continue
        if not settings.above(float(row["val/nll"]), reference):
            break
        steps.insert(0, int(row["step"]))
    return steps


class TrainingDiverged(RuntimeError):
    """The loss, the gradient or the weights became NaN/inf, or the validation NLL stayed far above
    its best (the divergence rule); the message names step, loss and lr. ``settings``: the fit
    settings its fix names (the learning rate and the gradient clip; the rule's own for the rule)."""

    settings: tuple[str, ...] = ("lr", "grad_clip")

    def __init__(
        self,
        message: str,
        step: int,
        loss: float,
        grad_norm: float,
        lr: float,
        settings: tuple[str, ...] | None = None,
        diverged_from: int | None = None,
    ) -> None:
        super().__init__(message)
        self.step, self.loss, self.grad_norm, self.lr = step, loss, grad_norm, lr
        if settings is not None:
            self.settings = tuple(settings)
        #: the first step whose model is judged diverged (a checkpoint of an earlier step is not)
        self.diverged_from = step if diverged_from is None else diverged_from


def _learning_rate(optimizer: torch.optim.Optimizer) -> float:
    return float(optimizer.param_groups[0]["lr"])


def check_finite_step(step: int, loss: float, grad_norm: float, optimizer: torch.optim.Optimizer) -> None:
    """Raise :class:`TrainingDiverged` unless step ``step``'s loss and gradient norm are finite."""
    if math.isfinite(loss) and math.isfinite(grad_norm):
        return
    lr = _learning_rate(optimizer)
    raise TrainingDiverged(
        f"training diverged at step {step}: loss {loss:.6g}, gradient norm {grad_norm:.6g}, learning rate "
        f"{lr:.6g}; stopped before the update (the weights of step {step - 1} are the last ones). "
        "Lower the learning rate or clip the gradient norm (grad_clip).",
        step,
        loss,
        grad_norm,
        lr,
    )


def check_finite_weights(step: int, model: torch.nn.Module, loss: float, optimizer) -> None:
    """Raise :class:`TrainingDiverged` when the update of step ``step`` made a weight NaN/inf."""
    bad = [n for n, p in model.named_parameters() if not bool(torch.isfinite(p).all())]
    if bad:
        lr = _learning_rate(optimizer)
        raise TrainingDiverged(
            f"training diverged at step {step}: the update made the weights {bad[:3]} NaN/inf (loss before "
            f"the update {loss:.6g}, learning rate {lr:.6g}). Lower the learning rate or clip the gradient norm (grad_clip).",
            step,
            loss,
            float("nan"),
            lr,
        )


# validate(net, step, final) -> {metric: value}; checkpoint(step, history) -> None;
# on_best(step, val_nll) -> None when a validation beats the best validation NLL so far
Validate = Callable[[torch.nn.Module, int, bool], dict]
Checkpoint = Callable[[int, list], None]
OnBest = Callable[[int, float], None]


def objective_step(
    model: torch.nn.Module, batch, settings: FitSettings
) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """(objective to descend, the IRL loss alone, details with ``plan`` and ``visitation``) of one batch."""
    reward = model(batch.features)
    if settings.objective == "visitation":
        loss, details = maxent_loss(
            batch.mdp,
            reward,
            batch.expert,
            batch.starts,
            reduction="mean",
            return_details=True,
            **batch.planner_args(),
        )
        if batch.cut_starts is not None:
            # Demonstrations cut short: minus log Z from where each stops, so that their term is
            # the likelihood of the path up to there (Batch.cut_starts; gradient D - D_cut - D_E).
            cut_loss, cut = maxent_loss(
                batch.mdp,
                reward,
                torch.zeros_like(batch.expert),
                batch.cut_starts,
                reduction="mean",
                return_details=True,
                **batch.planner_args(),
            )
            loss = loss - cut_loss
            details["visitation"] = details["visitation"] - cut["visitation"]
    elif batch.horizon is None:  # discounted: the exact likelihood with its implicit gradient
        w = batch.demos.weights(batch.size).to(reward.dtype) / batch.size
        # tol 1e-7: V to 1e-7 nats and the visitation mass to 1e-7 of its total (the weights sum
        # to 1): far below the noise of a sampled batch, and a third fewer iterations than 1e-10.
        loss, plan = stationary_nll(
            batch.mdp, reward, batch.demos, w, gamma=batch.gamma, tol=1e-7, return_plan=True
        )
        with torch.no_grad():
            visits = expected_visitation(plan, batch.starts).to(reward.dtype)
        details = {"plan": plan, "visitation": visits}
    else:  # finite horizon: the exact likelihood, its gradient from one forward pass (no graph)
        w = batch.demos.weights(batch.size).to(reward.dtype) / batch.size  # mean over each map's demos
        loss, plan = finite_nll(batch.mdp, reward, batch.demos, w, return_plan=True, **batch.planner_args())
        details = {"plan": plan, "visitation": None}
        if settings.track_visitation:
            with torch.no_grad():
                details["visitation"] = expected_visitation(plan, batch.starts).to(reward.dtype)
    objective = loss
    if settings.reward_l2:
        # MaxEnt IRL's loss is unbounded below when sampled expert visitations are not any
        # policy's (stochastic dynamics): a small penalty on reward size keeps it bounded.
        mask = (
            batch.mdp.state_mask.unsqueeze(1)
            if reward.ndim > batch.mdp.state_mask.ndim
            else batch.mdp.state_mask
        )
        sq = (reward * mask).pow(2).flatten(1).sum(1) / mask.flatten(1).sum(1)
        objective = loss + float(settings.reward_l2) * sq.mean()
    return objective, loss, details


def fit_maxent(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    problem: Problem,
    settings: FitSettings,
    rng: np.random.Generator,
    *,
    step: int = 0,
    history: list | None = None,
    logger: Logger | None = None,
    validate: Validate | None = None,
    image_problem: Problem | None = None,
    checkpoint: Checkpoint | None = None,
    on_best: OnBest | None = None,
    best: tuple[int | None, float] = (None, math.inf),
    untrained_nll: float = math.inf,
    job: distributed.Dist | None = None,
) -> int:
    """Deep MaxEnt IRL steps from ``step`` until ``settings.steps``; returns the last step.

    ``model`` may be DDP-wrapped (``job``): every rank samples the same maps (same ``rng``) and
    plans its share; rank 0 alone validates, logs images, checkpoints and prints progress.
    ``history`` (a list) receives one row per step: loss, visitation L1, gradient norm, and the
    validation metrics at validation steps. Raises :class:`TrainingDiverged` on a non-finite
    loss, gradient or weight (before that step's update and checkpoint). With
    ``settings.early_stop_patience`` the loop ends early (a last checkpoint is written) once that
    many validations in a row bring no better validation NLL. ``best`` is the (step, validation
    NLL) of the best model so far (a resumed run passes its own); ``on_best`` hears of each better one.
    ``untrained_nll``: the untrained model's validation NLL, the divergence rule's other reference
    (module docstring; ``settings.diverge_factor`` and ``diverge_patience``).
    """
    job = job or distributed.Dist()
    logger = logger or Logger(None)
    history = history if history is not None else []
    net = distributed.unwrap(model)
    n_steps = int(settings.steps)
    batch_maps = min(int(settings.batch_maps), problem.n_maps)
    t_last, s_last = time.perf_counter(), step
    best_step, best_nll = best
    since_best = validations_since(history, best_step)
    above = validations_above(history, settings, min(best_nll, untrained_nll))
    if settings.early_stop_patience and job.enabled:
        raise ValueError(
            "early stopping runs in one process (only rank 0 validates); set early_stop_patience=0"
        )
    while step < n_steps:
        if settings.lr is not None:
            for g in optimizer.param_groups:
                g["lr"] = float(settings.lr) * settings.lr_factor(step)
        idx = np.sort(rng.choice(problem.n_maps, size=batch_maps, replace=False))  # same on every rank
        batch = problem.batch(job.share(idx))
        t0 = time.perf_counter()
        try:
            objective, loss, details = objective_step(model, batch, settings)
        except RewardError as e:  # the network's rewards are NaN/inf: the weights diverged
            lr = _learning_rate(optimizer)
            raise TrainingDiverged(
                f"training diverged at step {step + 1}: the reward network's output is not finite ({e}); "
                f"learning rate {lr:.6g}. Lower the learning rate or clip the gradient norm (grad_clip).",
                step + 1,
                math.nan,
                math.nan,
                lr,
            ) from e
        optimizer.zero_grad(set_to_none=True)
        objective.backward()
        clip = float(settings.grad_clip) if settings.grad_clip else math.inf
        grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), clip))
        loss_value = float(loss.detach())
        check_finite_step(step + 1, loss_value, grad_norm, optimizer)
        optimizer.step()
        step += 1
        check_finite_weights(step, net, loss_value, optimizer)
        dt = time.perf_counter() - t0
        with torch.no_grad():
            visits = details["visitation"]
            l1 = math.nan if visits is None else float((visits - batch.expert).abs().flatten(1).sum(1).mean())
        row = {"step": step, "loss": loss_value, "visitation_l1": l1, "grad_norm": grad_norm}
        history.append(row)
        logger.scalars(
            {
                f"losses/{settings.objective}": row["loss"],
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
        last = step == n_steps
        stop = False
        if validate is not None and settings.eval_every and (step % int(settings.eval_every) == 0 or last):
            res = validate(net, step, last)
            logger.scalars({f"val/{k}": v for k, v in res.items() if isinstance(v, float)}, step)
            row.update({f"val/{k}": v for k, v in res.items()})
            nll = float(res.get("nll", math.nan))
            reference = min(best_nll, untrained_nll)
            if settings.above(nll, reference):
                above.append(step)
                since_best += 1
                _diverging(step, nll, reference, best_step, best_nll, above, settings, optimizer)
            elif math.isfinite(nll) and nll < best_nll:
                best_step, best_nll, since_best, above = step, nll, 0, []
                if on_best is not None:
                    on_best(step, nll)
            else:
                since_best, above = since_best + 1, []
                if not math.isfinite(nll):
                    log.warning("step %d: validation NLL is %s; the best model so far is kept", step, nll)
            if settings.early_stop_patience and since_best >= settings.early_stop_patience and not last:
                stop = True
                log.info(
                    "step %d: no better validation NLL in %d validations (best %.4g): stopping early",
                    step,
                    since_best,
                    best_nll,
                )
        logger.scalars({"train/lr": _learning_rate(optimizer)}, step)
        last = last or stop
        if (
            image_problem is not None
            and settings.image_every
            and (step % int(settings.image_every) == 0 or last)
        ):
            log_map_images(net, image_problem, int(settings.image_maps), logger, step)
        if (
            checkpoint is not None
            and settings.checkpoint_every
            and (step % int(settings.checkpoint_every) == 0 or last)
        ):
            checkpoint(step, history)
        if settings.log_every and (step % int(settings.log_every) == 0 or last):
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
        if stop:
            break
    return step


def _diverging(
    step: int,
    nll: float,
    reference: float,
    best_step: int | None,
    best_nll: float,
    above: list[int],
    settings: FitSettings,
    optimizer,
) -> None:
    """Warn of an above validation; raise :class:`TrainingDiverged` at the ``diverge_patience``-th
    in a row (before this step's checkpoint: the best checkpoint stays the best model)."""
    of = (
        f"the best validation NLL (step {best_step})"
        if best_step is not None and reference == best_nll
        else "the untrained model's validation NLL"
    )
    what = f"val/nll {nll:.6g} is above {settings.diverge_factor:g} x {reference:.6g}, {of}"
    if len(above) < settings.diverge_patience:
        log.warning(
            "step %d: %s (%d of %d in a row stop the run)", step, what, len(above), settings.diverge_patience
        )
        return
    lr = _learning_rate(optimizer)
    raise TrainingDiverged(
        f"training diverged at step {step}: {what}, at {len(above)} validations in a row (steps "
        f"{', '.join(map(str, above))}; the rule: diverge_factor={settings.diverge_factor:g}, "
        f"diverge_patience={settings.diverge_patience}); learning rate {lr:.6g}; stopped before this "
        "step's checkpoint. Lower the learning rate or clip the gradient norm (grad_clip).",
        step,
        nll,
        math.nan,
        lr,
        ("lr", "grad_clip", "diverge_factor", "diverge_patience"),
        above[0],
    )


@torch.no_grad()
def log_map_images(model, problem: Problem, n: int, logger: Logger, step: int) -> None:
    """Reward, value, expert and expected visitation maps of the first ``n`` maps with
    demonstrations (maps whose states are (H, W) cells)."""
    if logger.writer is None or len(problem.mdp.state_shape) != 2:
        return
    maps = sorted(set(problem.demos.batch.tolist()))[:n]
    b = problem.batch(maps)
    reward = model(b.features)
    plan = soft_value_iteration(b.mdp, reward, **b.planner_args())
    D = expected_visitation(plan, b.starts)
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
