"""Evaluate a reward network on a problem (a dataset split): every metric that applies.

Grid maps: demonstration NLL, visitation L1, EVD (when a true reward exists; the world's own
discount and dynamics), and for goal-directed maps the planned paths' success rate and modified
Hausdorff distance to the expert paths (cells and metres). Lattices: NLL, visitation L1 and the
held-out action accuracy (the soft-optimal policy's most likely action at the decision node
against the expert's). Demonstrations cut short before their goal count in the NLL (the
likelihood of the path up to where it stops) and the visitation L1, not in success and MHD.
"""

from __future__ import annotations

import numpy as np
import torch

from deep_irl.data import Problem
from deep_irl.eval.lattice import evaluate_lattice_paths
from deep_irl.eval.metrics import (
    demo_nll,
    expected_value_difference,
    modified_hausdorff,
    planned_paths,
    visitation_l1,
)
from deep_irl.planning import expected_visitation, soft_value_iteration
from deep_irl.rewards import RewardNet


@torch.no_grad()
def evaluate(
    model: RewardNet,
    problem: Problem,
    *,
    batch_size: int = 32,
    world_gamma: float | None = None,
    paths: bool = True,
    planner_kwargs: dict | None = None,
    success_tolerance: float = 0.1,
) -> dict:
    """Metrics of ``model`` on ``problem`` (means over demonstrations / maps)."""
    if problem.kind == "lattice_paths":  # car-like paths on a pose lattice: deep_irl.eval.lattice
        return evaluate_lattice_paths(
            model,
            problem,
            batch_size=batch_size,
            planner_kwargs=planner_kwargs,
            success_tolerance=success_tolerance,
            paths=paths,
        )
    model.eval()
    kw = planner_kwargs or {}
    nll_sum, n_demos, l1_sum, evd_sum, acc_hits, acc_n = 0.0, 0, 0.0, 0.0, 0, 0
    successes, reached, subopt, mhd_cells, mhd_m = [], [], [], [], []
    n_cut = 0
    has_goals = problem.kind == "grid" and bool(problem.mdp.terminal.any())
    # EVD is defined for the discounted worlds (Levine 2011); goal maps use success / MHD instead.
    do_evd = (
        problem.kind == "grid"
        and problem.true_reward is not None
        and world_gamma is not None
        and world_gamma < 1
    )
    for idx in problem.map_batches(batch_size):
        try:
            b = problem.batch(idx)
        except ValueError:
            continue  # maps without demonstrations
        reward = model(b.features)
        nll = demo_nll(b.mdp, reward, b.demos, **b.plan_kwargs)
        nll_sum += nll * len(b.demos)
        n_demos += len(b.demos)
        plan = soft_value_iteration(b.mdp, reward, **b.plan_kwargs, **kw)
        D = expected_visitation(plan, b.starts)
        if b.cut_starts is not None:  # paths cut short: expected visits up to where each stops
            D = D - expected_visitation(plan, b.cut_starts)
        l1_sum += float(visitation_l1(D, b.expert).sum())
        if do_evd:
            evd_sum += float(expected_value_difference(b.mdp, b.true_reward, reward, world_gamma).sum())
        if problem.kind == "lattice" and b.demos.actions is not None:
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
        if has_goals and paths:
            W = b.mdp.state_shape[-1]
            true_r = None if b.true_reward is None else b.true_reward.double().cpu().numpy()
            for i, (cells, ok) in enumerate(planned_paths(b.mdp, reward, b.demos)):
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
    out: dict = {
        "nll": nll_sum / max(n_demos, 1),
        "visitation_l1": l1_sum / max(problem.n_maps, 1),
        "n_demos": n_demos,
        "n_maps": problem.n_maps,
    }
    if do_evd:
        out["evd"] = evd_sum / problem.n_maps
    if acc_n:
        out["action_accuracy"] = acc_hits / acc_n
    if n_cut:
        out["n_incomplete_demos"] = n_cut
    if successes:
        out["success_rate"] = float(np.mean(successes))
        out["reach_rate"] = float(np.mean(reached))
        if subopt:
            out["true_cost_excess"] = float(np.mean(subopt))
        out["mhd_cells"] = float(np.mean(mhd_cells))
        out["mhd_m"] = float(np.mean(mhd_m))
    model.train()
    return out
