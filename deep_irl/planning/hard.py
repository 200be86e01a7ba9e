"""Hard (max) value iteration and exact policy evaluation, on the same transition operators.

Used for experts (demonstrations from the optimal policy under a true reward) and for the
expected value difference metric. Same semantics as the soft planner (docs/mdp.md): a state
reward is collected at every visited state, terminal states collect their reward on arrival.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from deep_irl.planning.bellman import MDPLike, hard_backup, normalize_reward, terminal_reward
from deep_irl.planning.fixed_point import check_horizon_gamma, fixed_point


@dataclass
class HardPlan:
    """Optimal values and greedy policy.

    Attributes:
        values: (T + 1, B, *state) for a finite horizon, else (B, *state).
        greedy: long (T, B, *state) or (B, *state): the first maximising action (ties broken
            towards the lower action index, so *stay* wins ties).
    """

    values: torch.Tensor
    greedy: torch.Tensor
    horizon: int | None
    gamma: float
    iterations: int
    residual: float

    def policy(self, n_actions: int, t: int | None = None) -> torch.Tensor:
        """The greedy policy as one-hot probabilities (B, A, *state)."""
        a = self.greedy if self.horizon is None else self.greedy[t]
        return torch.nn.functional.one_hot(a, n_actions).movedim(-1, 1).to(self.values.dtype)


def value_iteration(
    mdp: MDPLike,
    reward: torch.Tensor,
    *,
    horizon: int | None = None,
    gamma: float | None = None,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    reach_goal: bool = False,
) -> HardPlan:
    """V(s) = max_a [r(s, a) + gamma E V(s')]: finite horizon (V_T = 0, or -inf with
    ``reach_goal``: the best path that reaches a terminal state by step T - 1) or the discounted
    fixed point."""
    reward = normalize_reward(mdp, reward)
    horizon, gamma = check_horizon_gamma(horizon, gamma)
    B = reward.shape[0]
    v = reward.new_zeros((B, *mdp.state_shape))
    if reach_goal:
        if horizon is None or not bool(mdp.terminal.any()):
            raise ValueError("reach_goal needs a finite horizon and terminal states")
        v = torch.full_like(v, float("-inf"))
    if horizon is not None:
        vs, args = [v], []
        for _ in range(horizon):
            v, a = hard_backup(mdp, reward, v, gamma)
            vs.append(v)
            args.append(a)
        return HardPlan(torch.stack(vs[::-1]), torch.stack(args[::-1]), horizon, gamma, horizon, 0.0)
    v, it, residual, _ = fixed_point(
        lambda x: hard_backup(mdp, reward, x, gamma)[0],
        v,
        tol=tol,
        max_iter=max_iter,
        what="value iteration",
        gamma=gamma,
    )
    _, a = hard_backup(mdp, reward, v, gamma)
    return HardPlan(v, a, None, gamma, it, residual)


def policy_evaluation(
    mdp: MDPLike,
    reward: torch.Tensor,
    policy: torch.Tensor,
    *,
    gamma: float,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> torch.Tensor:
    """V^pi for a stationary policy (B, A, *state) under the discounted reward: (B, *state)."""
    reward = normalize_reward(mdp, reward)
    sa = reward.ndim == len(mdp.state_shape) + 2
    r_pi = (policy * reward).sum(1) if sa else reward
    v = torch.zeros_like(r_pi)
    live = mdp.state_mask & ~mdp.terminal
    r_term = terminal_reward(mdp, reward)
    for _ in range(max_iter):
        new = r_pi + gamma * (policy * mdp.expect(v)).sum(1)
        new = torch.where(mdp.terminal, r_term, new).masked_fill(~mdp.state_mask, 0.0)
        done = float((new - v).abs().max()) <= tol
        v = new
        if done:
            break
    return torch.where(live | mdp.terminal, v, torch.zeros_like(v))
