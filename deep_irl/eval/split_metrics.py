"""Held-out metrics of a reward network on a problem (a dataset split): every metric that applies.

:func:`evaluate_split` dispatches on the dataset kind:

* grid maps: demonstration NLL, visitation L1, EVD (when a true reward exists; the world's own
  discount and dynamics), and for goal-directed maps the planned paths' success rate and
  modified Hausdorff distance to the expert paths (cells and metres). Demonstrations cut short
  before their goal count in the NLL (the likelihood of the path up to where it stops) and the
  visitation L1, not in success and MHD;
* TTC lattices: NLL, visitation L1 and the held-out action accuracy (the soft-optimal policy's
  most likely action at the decision node against the expert's);
* pose lattices: NLL, visitation L1 and the planned primitive paths' metrics
  (:class:`deep_irl.eval.pose_lattice.PosePathMetrics`), and the learned primitive weights.
"""

from __future__ import annotations

from functools import singledispatch

import numpy as np
import torch

from deep_irl.data import GridDataset, PoseLatticeDataset, Problem, TTCLatticeDataset
from deep_irl.eval.metrics import (
    demo_nll,
    expected_value_difference,
    modified_hausdorff,
    planned_paths,
    visitation_l1,
)
from deep_irl.eval.pose_lattice import PosePathMetrics
from deep_irl.planning import expected_visitation, soft_value_iteration
from deep_irl.rewards import RewardNet


@torch.no_grad()
def evaluate_split(
    model: RewardNet,
    problem: Problem,
    *,
    batch_size: int = 32,
    world_gamma: float | None = None,
    paths: bool = True,
    success_tolerance: float = 0.1,
) -> dict:
    """Metrics of ``model`` on ``problem`` (means over demonstrations / maps), planned with
    ``problem.planner``: the metrics of the problem's dataset kind (module docstring).
    ``world_gamma``: the discount EVD is measured with (grid maps with a true reward);
    ``paths``: also plan paths to the goals (success rate, MHD); ``success_tolerance``: a path
    succeeds within this fraction of the expert's true cost."""
    model.eval()
    try:
        return _metrics(
            problem.dataset,
            model,
            problem,
            batch_size=batch_size,
            world_gamma=world_gamma,
            paths=paths,
            success_tolerance=success_tolerance,
        )
    finally:
        model.train()


@singledispatch
def _metrics(dataset, model, problem: Problem, **kw) -> dict:
    raise TypeError(f"no held-out metrics for {type(dataset).__name__}")


def _likelihood_and_visits(model, problem: Problem, batch_size: int):
    """(batch, reward, plan, NLL of the batch's demonstrations, visitation L1 per map) of every
    batch of maps with demonstrations: what every kind's metrics start from."""
    for idx in problem.map_batches(batch_size):
        try:
            b = problem.batch(idx)
        except ValueError:
            continue  # maps without demonstrations
        reward = model(b.features)
        nll = demo_nll(b.mdp, reward, b.demos, **b.planner_args())
        plan = soft_value_iteration(b.mdp, reward, **b.planner_args())
        D = expected_visitation(plan, b.starts)
        if b.cut_starts is not None:  # paths cut short: expected visits up to where each stops
            D = D - expected_visitation(plan, b.cut_starts)
        expert = b.expert if D.shape == b.expert.shape else b.demos.visitation(b.mdp, dtype=D.dtype)
        yield b, reward, plan, nll, visitation_l1(D, expert)


class _Totals:
    """The NLL (per demonstration) and visitation L1 (per map) of a whole problem."""

    def __init__(self, problem: Problem) -> None:
        self.n_maps, self.nll_sum, self.n_demos, self.l1_sum = problem.n_maps, 0.0, 0, 0.0

    def add(self, b, nll: float, l1: torch.Tensor) -> None:
        self.nll_sum += nll * len(b.demos)
        self.n_demos += len(b.demos)
        self.l1_sum += float(l1.sum())

    def summary(self) -> dict:
        return {
            "nll": self.nll_sum / max(self.n_demos, 1),
            "visitation_l1": self.l1_sum / max(self.n_maps, 1),
            "n_demos": self.n_demos,
            "n_maps": self.n_maps,
        }


@_metrics.register
def _ttc_metrics(dataset: TTCLatticeDataset, model, problem: Problem, **kw) -> dict:
    totals, acc_hits, acc_n = _Totals(problem), 0, 0
    for b, _reward, plan, nll, l1 in _likelihood_and_visits(model, problem, kw["batch_size"]):
        totals.add(b, nll, l1)
        if b.demos.actions is None:
            continue
        t = b.demos.start_times(b.horizon) if b.horizon is not None else None
        acts = b.demos.actions[:, 0]
        for tt in torch.unique(t).tolist() if t is not None else [None]:
            sel = (t == tt) if t is not None else torch.ones_like(acts, dtype=torch.bool)
            sel = sel & (acts >= 0)
            if not bool(sel.any()):
                continue
            logp = plan.log_policy(tt)  # (B, A, S)
            chosen = logp[b.demos.batch[sel], :, b.demos.states[sel, 0]].argmax(-1)
            acc_hits += int((chosen == acts[sel]).sum())
            acc_n += int(sel.sum())
    out = totals.summary()
    if acc_n:
        out["action_accuracy"] = acc_hits / acc_n
    return out


@_metrics.register
def _pose_metrics(dataset: PoseLatticeDataset, model, problem: Problem, **kw) -> dict:
    totals, paths = _Totals(problem), PosePathMetrics(dataset, kw["success_tolerance"])
    for b, reward, _plan, nll, l1 in _likelihood_and_visits(model, problem, kw["batch_size"]):
        totals.add(b, nll, l1)
        if kw["paths"]:
            paths.add(b, reward)
    out = totals.summary()
    out.update(paths.results())
    if hasattr(model, "weight_dict"):
        out.update({f"primitive_weight/{k}": v for k, v in model.weight_dict().items()})
    return out


@_metrics.register
def _grid_metrics(
    dataset: GridDataset,
    model,
    problem: Problem,
    *,
    batch_size: int,
    world_gamma: float | None,
    paths: bool,
    success_tolerance: float,
) -> dict:
    totals, evd_sum = _Totals(problem), 0.0
    successes, reached, subopt, mhd_cells, mhd_m = [], [], [], [], []
    n_cut = 0
    has_goals = bool(problem.mdp.terminal.any())
    # EVD is defined for the discounted worlds (Levine 2011); goal maps use success / MHD instead.
    do_evd = problem.true_reward is not None and world_gamma is not None and world_gamma < 1
    for b, reward, _plan, nll, l1 in _likelihood_and_visits(model, problem, batch_size):
        totals.add(b, nll, l1)
        if do_evd:
            evd_sum += float(expected_value_difference(b.mdp, b.true_reward, reward, world_gamma).sum())
        if has_goals and paths:
            W = b.mdp.state_shape[-1]
            true_r = None if b.true_reward is None else b.true_reward.double().cpu().numpy()
            found = planned_paths(b.mdp, reward, b.demos, memory_gb=problem.planner.memory_gb)
            for i, (cells, ok) in enumerate(found):
                if b.complete is not None and not bool(b.complete[i]):
                    n_cut += 1  # an expert path cut short has no full cost to compare with
                    continue
                L = int(b.demos.lengths[i])
                flat = b.demos.states[i, :L].cpu().numpy()
                expert_cells = np.stack([flat // W, flat % W], 1)
                m = modified_hausdorff(cells, expert_cells)
                good = ok
                if true_r is not None:
                    bi = int(b.demos.batch[i])
                    cost = -float(true_r[bi][cells[:, 0], cells[:, 1]].sum())
                    best = -float(true_r[bi][expert_cells[:, 0], expert_cells[:, 1]].sum())
                    ratio = cost / best - 1.0 if best > 0 else 0.0
                    if ok:
                        subopt.append(ratio)
                    good = ok and ratio <= success_tolerance
                reached.append(ok)
                successes.append(good)
                mhd_cells.append(m)
                mhd_m.append(m * float(problem.cell_size[int(b.index[int(b.demos.batch[i])])]))
    out = totals.summary()
    if do_evd:
        out["evd"] = evd_sum / problem.n_maps
    if n_cut:
        out["n_incomplete_demos"] = n_cut
    if successes:
        out["success_rate"] = float(np.mean(successes))
        out["reach_rate"] = float(np.mean(reached))
        if subopt:
            out["true_cost_excess"] = float(np.mean(subopt))
        out["mhd_cells"] = float(np.mean(mhd_cells))
        out["mhd_m"] = float(np.mean(mhd_m))
    return out
