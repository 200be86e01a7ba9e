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
    greedy_paths,
    policy_evaluation,
    value_iteration,
)
from deep_irl.planning.bellman import is_state_reward, normalize_reward
from deep_irl.planning.checkpoints import DEFAULT_MEMORY_GB
from deep_irl.planning.likelihood import finite_log_likelihood
from deep_irl.planning.search import least_cost_to_goal, mdp_graph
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
    mdp: MDPLike,
    reward: torch.Tensor,
    demos: Trajectories,
    search_factor: float = 2.0,
    memory_gb: float | None = DEFAULT_MEMORY_GB,
) -> list[tuple[np.ndarray, bool]]:
    """For each demonstration on a goal map: the path the reward plans from its start to the goal.

    The plan is the best path that reaches a goal within ceil(search_factor * L) states, L the
    demonstration's length: hard value iteration with the goals terminal and ``reach_goal``,
    rolled out greedily (:func:`~deep_irl.planning.greedy_paths`, memory within ``memory_gb``).
    Where the reward is nowhere positive, Dijkstra's least-cost path to the nearest goal
    (:func:`~deep_irl.planning.search.least_cost_to_goal`) is that plan whenever it fits the
    steps (no shorter path is cheaper), found in seconds on a 10^6-cell map; only a path that
    does not fit goes to value iteration. Between paths of equal cost the two may choose
    differently. Deterministic grids only. Returns ((cells (L', 2), reached) per demonstration,
    in order); ``reached`` is False when no path reaches the goal in time.
    """
    if not isinstance(mdp, GridMDP) or not mdp.deterministic:
        raise ValueError("planned_paths needs a deterministic GridMDP")
    B, W = mdp.batch_size, mdp.state_shape[-1]
    steps = torch.ceil(demos.lengths.double() * search_factor).long().clamp(min=2)
    r = normalize_reward(mdp, reward.double())
    starts = demos.states[:, 0].cpu().numpy()
    maps = demos.batch.cpu().numpy()
    found: dict[int, tuple[np.ndarray, bool]] = {}
    if is_state_reward(mdp, r) and not bool((r > 0).any()):
        cost = (-r).cpu().numpy()
        term = mdp.terminal.reshape(B, -1).cpu().numpy()
        for b in np.unique(maps).tolist():
            graph, goals = mdp_graph(mdp, b, cost[b]), np.flatnonzero(term[b])
            for i in np.flatnonzero(maps == b).tolist():
                if term[b, starts[i]]:
                    found[i] = (np.array([starts[i]]), True)
                    continue
                path = least_cost_to_goal(graph, int(starts[i]), goals)
                if path is None:  # no goal reachable at all: none within the steps either
                    found[i] = (np.array([starts[i]]), False)
                elif len(path) <= int(steps[i]):
                    found[i] = (path, True)
    rest = [i for i in range(len(demos)) if i not in found]
    if rest:  # value iteration on the maps these demonstrations are on, no others
        sel = torch.tensor(rest, device=demos.batch.device)
        used, batch = torch.unique(demos.batch[sel], return_inverse=True)
        positions, reached = greedy_paths(
            mdp.select(used),
            r[used],
            batch,
            demos.states[sel, 0],
            steps[sel],
            reach_goal=True,
            memory_gb=memory_gb,
        )
        seq = positions.cpu().numpy()
        entry = (int(steps[sel].max()) - steps[sel]).cpu().numpy()
        for j, i in enumerate(rest):
            p = seq[j, entry[j] :]
            # cut the repeated final state once the rollout stopped
            last = int(np.flatnonzero(p != p[-1])[-1]) + 2 if np.any(p != p[-1]) else 1
            found[i] = (p[:last], bool(reached[j]))
    return [(np.stack([p // W, p % W], 1), ok) for p, ok in (found[i] for i in range(len(demos)))]
