"""Evaluation metrics (docs/metrics.md defines each one).

* :func:`expected_value_difference` (EVD, Levine et al. 2011): value under the true reward of the
  policy optimal for the true reward minus that of the policy optimal for the learned reward,
  uniform start over passable cells, exact (hard value iteration and exact policy evaluation).
* :func:`demo_nll`: mean negative log-likelihood of demonstrations under the learned reward.
* :func:`visitation_l1`: L1 distance between expected and expert visitations, per map.
* :func:`planned_paths` + :func:`modified_hausdorff`: for goal-directed maps, the best path to
  the goal under the learned reward, and its modified Hausdorff distance to the expert path.
  A planned path *succeeds* when it reaches the goal and, where a true reward exists, its true
  cost is within ``success_tolerance`` of the expert path's (evaluate.py).
"""

from __future__ import annotations

import numpy as np
import torch

from deep_irl.mdp import GridMDP
from deep_irl.planning import (
    Trajectories,
    demo_log_likelihood,
    policy_evaluation,
    value_iteration,
)
from deep_irl.planning.likelihood import finite_log_likelihood
from deep_irl.planning.soft_vi import MDPLike


@torch.no_grad()
def expected_value_difference(
    mdp: MDPLike, true_reward: torch.Tensor, learned_reward: torch.Tensor, gamma: float, tol: float = 1e-8
) -> torch.Tensor:
    """EVD per map (B,): mean over states of V*_true - V^{pi_learned}_true (discounted, exact)."""
    n_actions = mdp.n_actions
    best = value_iteration(mdp, true_reward.double(), gamma=gamma, tol=tol)
    learned = value_iteration(mdp, learned_reward.double(), gamma=gamma, tol=tol)
    v_learned = policy_evaluation(mdp, true_reward.double(), learned.policy(n_actions), gamma=gamma, tol=tol)
    diff = (best.values - v_learned) * mdp.state_mask
    return diff.reshape(mdp.batch_size, -1).sum(1) / mdp.state_mask.reshape(mdp.batch_size, -1).sum(1)


@torch.no_grad()
def demo_nll(
    mdp: MDPLike,
    reward: torch.Tensor,
    demos: Trajectories,
    *,
    horizon: int | None = None,
    gamma: float | None = None,
    reach_goal: bool = False,
    **options,
) -> float:
    """Mean negative log-likelihood per demonstration (exact; nats). A finite horizon reads the
    values its backward pass records (:func:`~deep_irl.planning.likelihood.finite_log_likelihood`:
    memory within the planner's budget, ``options`` = method, compile, memory_gb); a discounted
    plan is the stationary fixed point."""
    if horizon is None:
        ll = demo_log_likelihood(mdp, reward, demos, horizon=None, gamma=gamma)
    else:
        g = 1.0 if gamma is None else gamma
        ll = finite_log_likelihood(
            mdp, reward, demos, horizon=horizon, gamma=g, reach_goal=reach_goal, **options
        )
    return float(-ll.mean())


def visitation_l1(expected: torch.Tensor, expert: torch.Tensor) -> torch.Tensor:
    """sum_s |D(s) - D_E(s)| per map (B,)."""
    return (expected - expert).abs().reshape(expected.shape[0], -1).sum(1)


def modified_hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Modified Hausdorff distance (Dubuisson & Jain 1994) between point sets (N, 2) and (M, 2):
    max(mean_i min_j |a_i - b_j|, mean_j min_i |a_i - b_j|), in the points' units."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    return float(max(d.min(1).mean(), d.min(0).mean()))


@torch.no_grad()
def planned_paths(
    mdp: MDPLike, reward: torch.Tensor, demos: Trajectories, search_factor: float = 2.0
) -> list[tuple[np.ndarray, bool]]:
    """For each demonstration on a goal map: the path the reward plans from its start to the goal.

    The planner is hard value iteration with the goals terminal and ``reach_goal`` (the best
    path that reaches a goal within ceil(search_factor * L) steps, L the demonstration's length),
    rolled out greedily. Deterministic grids only. Returns ((cells (L', 2), reached) per
    demonstration, in order); ``reached`` is False when no path reaches the goal in time.
    """
    if not isinstance(mdp, GridMDP) or not mdp.deterministic:
        raise ValueError("planned_paths needs a deterministic GridMDP")
    B, (H, W) = mdp.batch_size, mdp.state_shape
    S, A = H * W, mdp.n_actions
    steps = torch.ceil(demos.lengths.double() * search_factor).long().clamp(min=2)
    T = int(steps.max())
    plan = value_iteration(mdp, reward.double(), horizon=T, reach_goal=True)
    greedy = plan.greedy.reshape(T, B, S)
    cells = torch.arange(S, device=mdp.device).repeat(B)
    maps = torch.arange(B, device=mdp.device).repeat_interleave(S)
    nxt = mdp.successors_at(maps, cells)[0][..., 0].reshape(B, S, A)  # deterministic targets
    term = mdp.terminal.reshape(B, S)
    b, s = demos.batch, demos.states[:, 0].clone()
    t = T - steps
    ok = torch.isfinite(plan.values.reshape(T + 1, B, S)[t, b, s])
    path = [s.clone()]
    done = term[b, s] | ~ok
    for _ in range(T):
        if bool(done.all()):
            break
        a = greedy[t.clamp(max=T - 1), b, s]
        s = torch.where(done, s, nxt[b, s, a])
        t = t + 1
        path.append(s.clone())
        done = done | term[b, s] | (t >= T)
    seq = torch.stack(path, 1).cpu().numpy()
    reached = (term[b, s] & ok).cpu().numpy()
    out = []
    for i in range(len(demos)):
        p = seq[i]
        # cut the repeated final state once the rollout stopped
        last = int(np.flatnonzero(p != p[-1])[-1]) + 2 if np.any(p != p[-1]) else 1
        p = p[:last]
        out.append((np.stack([p // W, p % W], 1), bool(reached[i])))
    return out
